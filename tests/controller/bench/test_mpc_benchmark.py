"""The MPC benchmark: a short run's bookkeeping, its table and the docs writer."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from lpre_controller.bench.mpc_benchmark import mpc_section, time_mpc_steps, write_mpc_section


def test_a_start_up_of_steps_is_timed_and_converges():
    res = time_mpc_steps("linear", seed=3, perturbation=0.05, ipopt_every=0, repeats=1)

    assert res["n_steps"] == 150  # 1.5 s to 3 s at 10 ms
    assert res["fast_ms"].shape == res["fast_cpu_ms"].shape == (150,)
    assert sum(res["paths"].values()) == 150
    assert res["ipopt_ms"].size == 0
    assert res["final_error"] < 1e-3


def _result(ipopt: bool) -> dict:
    fast = np.full(10, 0.2)
    return {"fast_ms": fast, "fast_cpu_ms": fast, "per_repeat": [(0.2, 0.2)],
            "paths": Counter({"daqp": 10}), "ipopt_ms": np.full(2 if ipopt else 0, 500.0),
            "ipopt_fast_ms": np.full(2 if ipopt else 0, 0.25), "max_first_move_diff": 1e-8,
            "n_steps": 10, "final_error": 1e-5}


@pytest.mark.parametrize("ipopt", [True, False], ids=["with-ipopt", "fast-only"])
def test_section_lists_the_paths_timed(ipopt):
    text = mpc_section(_result(ipopt), "linear", 3, 0.05, 1, "python scripts/bench_mpc.py",
                       with_header=True)

    assert text.startswith("Command: `python scripts/bench_mpc.py` (")
    assert "(t = 1.5 to 3.0 s) on the linear plant" in text
    assert "| fast (DAQP), whole `step`, wall | 10 | 0.200 | 0.200 | 0.200 |" in text
    assert ("| reference (IPOPT), `solve` | 2 | 500.0 |" in text) == ipopt
    assert ("ratio of medians on the same steps: 2000x" in text) == ipopt
    assert "daqp: 10" in text


def test_section_without_header_starts_with_the_run():
    text = mpc_section(_result(False), "fs", 3, 0.05, 1, "cmd", with_header=False)

    assert text.startswith("Run: 10 steps of 10 ms")


def test_docs_writer_replaces_only_the_mpc_section(tmp_path):
    doc = tmp_path / "benchmarks.md"
    doc.write_text("# Benchmarks\n\n## Plant\n\nplant\n\n## MPC\n\nold\n\n## Campaign\n\nc\n")

    write_mpc_section("new figures", doc)

    assert doc.read_text() == ("# Benchmarks\n\n## Plant\n\nplant\n\n## MPC\n\nnew figures\n\n"
                               "## Campaign\n\nc\n")


def test_docs_writer_appends_a_missing_section(tmp_path):
    doc = tmp_path / "docs" / "benchmarks.md"

    write_mpc_section("figures", doc)
    write_mpc_section("figures again", doc)

    assert doc.read_text() == "# Benchmarks\n\n## MPC\n\nfigures again\n"
