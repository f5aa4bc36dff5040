"""The MPC benchmark: a short run's bookkeeping, its table and the docs writer."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from lpre_controller.bench import mpc_benchmark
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


def test_a_gap_runs_before_every_closed_loop_step(monkeypatch):
    """The gap's hook is called once per closed-loop step (150 from the hand-over at 1.5 s
    to 3 s), and each step is timed twice, wall and CPU."""
    calls = []
    monkeypatch.setattr(mpc_benchmark, "SWEEP_BYTES", 8 * 1024)  # the hook, not its cost
    real_gap = mpc_benchmark._gap

    def counting_gap(kind, sweep):
        hook = real_gap(kind, sweep)

        def counted(k, t):
            calls.append(t)
            hook(k, t)
        return counted
    monkeypatch.setattr(mpc_benchmark, "_gap", counting_gap)
    wall, cpu = mpc_benchmark.step_gap_times_ms("cache sweep")
    assert len(calls) == wall.size == cpu.size == 150
    assert calls[0] == pytest.approx(1.5) and np.all(np.diff(calls) > 0)
    assert np.all(wall > 0.0) and np.all(cpu > 0.0)


def test_an_unknown_gap_is_refused():
    with pytest.raises(ValueError, match="gap must be one of"):
        mpc_benchmark.step_gap_times_ms("nap")
