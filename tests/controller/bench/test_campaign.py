"""Campaign runner: executors, summary, and a small campaign on Dask and on a process pool.

The end-to-end tests run scripts/campaign.py's main() on 4 seeds with a short
window (t_end 1.7 s): once on a local Dask cluster on loopback (two worker
processes), once on the default process pool, and on the first two seeds in
this process, and check that all give the same runs bit for bit.
"""

from __future__ import annotations

import importlib.util
import json
import math

import pytest

from lpre_controller.bench.campaign import (
    RunResult,
    RunSpec,
    SerialExecutor,
    campaign_specs,
    distribution,
    holds_from,
    make_executor,
    run_campaign,
    sil_command,
    summarise,
)
from lpre_controller.errors import ControllerError

N_RUNS, T_END = 4, 1.7


@pytest.fixture(scope="module")
def campaign_script(repo_root):
    """scripts/campaign.py imported as a module."""
    spec = importlib.util.spec_from_file_location("lpre_campaign_script",
                                                  repo_root / "scripts" / "campaign.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# --- pieces ----------------------------------------------------------------------


def _square(v: int) -> int:
    return v * v


def test_serial_executor_keeps_order_and_indices():
    with SerialExecutor() as ex:
        got = list(ex.map_unordered(_square, [3, 1, 2]))
    assert got == [(0, 9), (1, 1), (2, 4)]


def test_process_executor_returns_every_index():
    with make_executor("process", workers=2) as ex:
        got = dict(ex.map_unordered(_square, list(range(6))))
    assert got == {i: i * i for i in range(6)}


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"kind": "threads"}, "unknown executor 'threads'"),
    ({"kind": "dask"}, "needs a scheduler address"),
    ({"kind": "process", "workers": 0}, "workers must be >= 1"),
], ids=["unknown-kind", "dask-without-address", "zero-workers"])
def test_make_executor_errors(kwargs, match):
    with pytest.raises(ControllerError, match=match):
        make_executor(**kwargs)


@pytest.mark.parametrize(("args", "match"), [
    ((0, "mpc"), "at least one run"),
    ((3, "mpc", -1), "seed0 must be >= 0"),
], ids=["no-runs", "negative-seed0"])
def test_campaign_specs_errors(args, match):
    with pytest.raises(ControllerError, match=match):
        campaign_specs(*args)


def test_campaign_specs_seeds_and_window():
    specs = campaign_specs(3, "pid", seed0=10, t_end_s=2.0)
    assert [s.seed for s in specs] == [10, 11, 12]
    assert all(s.controller == "pid" and s.t_end_s == 2.0 for s in specs)


@pytest.mark.parametrize("setpoint", [(1.0, 5.25, 6.0), (1.0, 5.25, 6.0, -1.0)],
                         ids=["three-values", "negative"])
def test_run_spec_rejects_bad_setpoint(setpoint):
    with pytest.raises(ControllerError, match="setpoint must be 4 positive numbers"):
        RunSpec("mpc", setpoint=setpoint)


@pytest.mark.parametrize(("verified", "expected"), [
    (1.5, True), (1.9, True), (1.9000001, False), (None, False),
], ids=["early", "at-1.9", "just-after", "violated-at-end"])
def test_holds_from(verified, expected):
    assert holds_from({"constraints_verified_s": verified}) is expected


def test_sil_command_rebuilds_the_run():
    cmd = sil_command(RunSpec("lqr", setpoint=(1.2, 5.25, 6.0, 1.0), seed=42))
    assert cmd == ("scripts/sil.py --controller lqr --setpoint 1.2 5.25 6 1 --seed 42 "
                   "--out runs/lqr_seed42")


def test_distribution_counts_undefined_and_percentiles():
    d = distribution([1.0, None, 3.0, 2.0])
    assert (d["n"], d["n_undefined"]) == (3, 1)
    assert d["mean"] == pytest.approx(2.0) and d["p50"] == pytest.approx(2.0)
    assert d["std"] == pytest.approx(1.0)
    assert distribution([None]) == {"n": 0, "n_undefined": 1}


def _fake(seed: int, verified, errors=(0.1, 0.1, 0.1, 0.1), error: str | None = None):
    spec = RunSpec("mpc", seed=seed)
    if error is not None:
        return RunResult(spec, None, False, 1.9, "", {}, 1.0, error=error)
    names = ("p_CC", "MR_CC", "MR_GG", "MR_PI")
    kpis = {"settling_time_s": 2.0, "overshoot_pct": 1.0, "constraints_verified_s": verified,
            "static_error_pct": dict(zip(names, errors, strict=True)), "settled": True,
            "constraints_always_held": verified == 1.5, "settling_time_final_value_s": 2.0,
            "iae_p_CC_s": 0.01, "max_omega_H": 1.0, "max_omega_O": 1.0,
            "worst_violation": {"MR_CC": 0.0 if verified is not None else 0.2},
            "time_violated_s": {"MR_CC": 0.0 if verified is not None else 0.5}}
    return RunResult(spec, kpis, holds_from(kpis), 1.9, f"d{seed}", {"failed": 0}, 1.0)


def test_summary_rate_worst_runs_and_failures():
    results = [_fake(0, 1.5), _fake(1, None), _fake(2, 1.8, (2.0, 0.1, 0.1, 0.1)),
               _fake(3, 2.2), _fake(4, None, error="SolverError: boom\ntrace")]
    s = summarise(results, worst=3)
    assert s["constraint_hold_rate"] == pytest.approx(2 / 5)
    assert s["n_failed_runs"] == 1
    assert s["seeds_not_holding"] == [1, 3, 4]
    # failed first, then violated at the end, then verified late
    assert [r["seed"] for r in s["worst_runs"]] == [4, 1, 3]
    assert s["worst_runs"][0]["error"] == "SolverError: boom"
    assert s["violated_limits"]["MR_CC"]["seeds"] == [1]
    assert s["kpis"]["constraints_verified_s"]["n_undefined"] == 1
    assert "--seed 1 " in s["worst_runs"][1]["sil_command"]


def test_summary_of_nothing_is_an_error():
    with pytest.raises(ControllerError, match="no results"):
        summarise([])


def test_run_campaign_puts_results_in_spec_order():
    class Reversed(SerialExecutor):
        def map_unordered(self, fn, items):
            yield from reversed(list(super().map_unordered(fn, items)))

    specs = campaign_specs(3, "no-such-controller")
    results = run_campaign(specs, Reversed())
    assert [r.spec.seed for r in results] == [0, 1, 2]
    assert all(not r.ok and "no-such-controller" in r.error for r in results)


# --- end to end: Dask on loopback and a process pool ------------------------------


@pytest.fixture(scope="module")
def dask_and_pool_runs(campaign_script, tmp_path_factory):
    distributed = pytest.importorskip("distributed")
    base = tmp_path_factory.mktemp("campaign")
    common = ["-n", str(N_RUNS), "--controller", "mpc", "--t-end", str(T_END),
              "--seed0", "7", "--no-progress"]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        rc_dask = campaign_script.main([*common, "--out", str(base / "dask"),
                                        "--scheduler", cluster.scheduler_address])
    rc_pool = campaign_script.main([*common, "--out", str(base / "pool"), "--workers", "2",
                                    "--no-plots"])
    rc_serial = campaign_script.main([*common[:1], "2", *common[2:], "--out",
                                      str(base / "serial"), "--serial", "--no-plots"])
    assert rc_serial == 0
    return base, rc_dask, rc_pool


def _summary(path):
    return json.loads((path / "summary.json").read_text())


def test_dask_campaign_writes_summary_and_plots(dask_and_pool_runs):
    base, rc, _ = dask_and_pool_runs
    assert rc == 0
    s = _summary(base / "dask")
    assert s["executor"] == "dask" and s["workers"] == 2
    assert s["n_runs"] == N_RUNS and s["n_failed_runs"] == 0
    assert 0.0 <= s["constraint_hold_rate"] <= 1.0
    assert s["constraint_hold_rate"] == pytest.approx(s["n_holding"] / N_RUNS)
    assert [r["seed"] for r in s["runs"]] == [7, 8, 9, 10]
    for key in ("settling_time_s", "overshoot_pct", "constraints_verified_s",
                "static_error_pct.p_CC", "static_error_pct.MR_PI"):
        d = s["kpis"][key]
        assert d["n"] + d["n_undefined"] == N_RUNS
        if d["n"]:
            assert d["min"] <= d["p5"] <= d["p50"] <= d["p95"] <= d["max"]
            assert math.isfinite(d["mean"]) and d["std"] >= 0.0
    assert len(s["worst_runs"]) == N_RUNS
    assert all(r["sil_command"].startswith("scripts/sil.py --controller mpc --setpoint ")
               for r in s["worst_runs"])
    assert s["t_end_s"] == T_END
    assert len(s["source"]["commit"]) == 40
    for name in ("histograms.png", "envelope.png", "runs.json"):
        assert (base / "dask" / name).stat().st_size > 0


def test_pool_dask_and_serial_give_identical_runs(dask_and_pool_runs):
    base, _, rc = dask_and_pool_runs
    assert rc == 0
    dask_runs = _summary(base / "dask")["runs"]
    pool = _summary(base / "pool")
    assert pool["executor"] == "process"
    assert pool["runs"] == dask_runs  # same seeds, same digests and KPIs, bit for bit
    # and in this process, one by one (the first two seeds)
    assert _summary(base / "serial")["runs"] == dask_runs[:2]
    assert all(len(r["digest"]) == 64 for r in dask_runs)
    assert not (base / "pool" / "histograms.png").exists()


@pytest.mark.parametrize(("extra", "match"), [
    (["-n", "0"], "-n must be at least 1"),
    (["-n", "2", "--serial", "--local-cluster", "2"], "exclude each other"),
    (["-n", "2", "--local-cluster", "0"], "--local-cluster must be at least 1"),
    (["-n", "2", "--t-end", "1.5"], "--t-end must lie in"),
], ids=["no-runs", "serial-and-cluster", "empty-cluster", "window"])
def test_cli_rejects_bad_arguments(campaign_script, tmp_path, capsys, extra, match):
    with pytest.raises(SystemExit) as exc:
        campaign_script.main([*extra, "--controller", "mpc", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert match in capsys.readouterr().err


def test_unreachable_scheduler_exits_2(campaign_script, tmp_path, capsys):
    pytest.importorskip("distributed")
    rc = campaign_script.main(["-n", "1", "--controller", "mpc", "--out", str(tmp_path),
                               "--scheduler", "tcp://127.0.0.1:9", "--scheduler-timeout", "1",
                               "--no-progress"])
    assert rc == 2
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err
