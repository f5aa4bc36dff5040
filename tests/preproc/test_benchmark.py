"""The preprocessor benchmark's grid, its markdown and the section writer."""

from __future__ import annotations

import pytest

from lpre_preproc.benchmark import (
    SECTION_TITLE,
    grid,
    solve_time_section,
    with_share,
    write_section,
)


def test_grid_is_the_supported_envelope():
    points = grid()

    assert len(points) == 94
    assert all(len(p) == 4 for p in points)
    assert {p[0] for p in points} == {0.7, 0.8, 0.85, 0.9, 1.0, 1.1, 1.2}


def test_nominal_share_gives_the_nominal_mr_pi():
    assert with_share(1.0, 6.0, 1.0, 1.0) == pytest.approx((1.0, 5.25, 6.0, 1.0))


def _result() -> dict:
    return {"n": 2, "build": 0.03, "cold": [0.002, 0.004], "warm": [0.001, 0.002],
            "cold_it": [6, 8], "warm_it": [5, 6], "cold_steps": [1, 1], "warm_steps": [1, 1],
            "refused": [((1.3, 5.25, 6.0, 1.0), 0.008, "needs A_VGH open\n to 176 %")],
            "hit": 3e-5}


def test_section_tables_cold_warm_and_refusals():
    text = solve_time_section(_result(), "cmd --repeat 1", repeat=1)

    assert text.startswith(f"{SECTION_TITLE}\n\nCommand: `cmd --repeat 1` (")
    assert "| cold | 3.0 | 3.8 | 4.0 | 7 / 8 | 1 / 1 |" in text
    assert "| warm | 1.5 |" in text
    assert "| [1.3, 5.25, 6.0, 1.0] | 8.0 | needs A_VGH open to 176 %... |" in text
    assert text.endswith("what to compare.\n")


def test_writer_replaces_the_section_and_keeps_the_others(tmp_path):
    doc = tmp_path / "benchmarks.md"
    doc.write_text("# Benchmarks\n\n## Plant\n\np\n\n## Preprocessor\n\nold\n\n## MPC\n\nm\n")

    write_section(doc, f"{SECTION_TITLE}\n\nnew\n")

    text = doc.read_text()
    assert text.startswith("# Benchmarks\n\n## Plant\n\np\n\n## Preprocessor\n\nnew\n")
    assert text.endswith("## MPC\n\nm\n")
    assert "old" not in text and text.count(SECTION_TITLE) == 1


def test_writer_appends_to_a_new_file(tmp_path):
    doc = tmp_path / "benchmarks.md"

    write_section(doc, f"{SECTION_TITLE}\n\nnew\n")

    assert doc.read_text() == f"# Benchmarks\n\n{SECTION_TITLE}\n\nnew\n"
