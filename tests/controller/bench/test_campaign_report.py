"""A campaign run and reported (lpre_controller.bench.campaign_report), end to end.

The campaign runs 4 seeds with a short window (t_end 1.7 s): once on a local
Dask cluster on loopback (two worker processes), once on the default process
pool, and on the first two seeds in this process, and all give the same runs
bit for bit. scripts/campaign.py's argument checks and its exit status for an
unreachable scheduler are checked by running the script.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from lpre_controller.bench.campaign_report import CampaignRequest, run_campaign_report

N_RUNS, T_END = 4, 1.7
# A short scenario with everything a scenario adds: a fault, noisy sensors, the
# Kalman estimator (the campaign's option); its seed is replaced by each run's.
SCENARIO = """\
description: "test: LOX pump head loss with noisy sensors, short window"
seed: 99
point: nominal
handover_s: 1.5
t_end_s: 1.7
faults:
  - kind: pump_head_loss
    pump: O
    t_s: 1.55
    magnitude: 0.05
sensors:
  preset: bench_class
  seed: 4
"""


@pytest.fixture(scope="module")
def dask_and_pool_runs(tmp_path_factory):
    distributed = pytest.importorskip("distributed")
    base = tmp_path_factory.mktemp("campaign")
    common = {"controller": "mpc", "n": N_RUNS, "t_end_s": T_END, "seed0": 7}
    scenario_file = base / "short.yaml"
    scenario_file.write_text(SCENARIO)
    scen = {"controller": "lqr", "n": 2, "seed0": 3, "scenario": str(scenario_file),
            "estimator": "kalman", "plots": False}
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        dask = run_campaign_report(CampaignRequest(**common,
                                                   scheduler=cluster.scheduler_address),
                                   base / "dask")
        run_campaign_report(CampaignRequest(**scen, scheduler=cluster.scheduler_address),
                            base / "scenario_dask")
    run_campaign_report(CampaignRequest(**scen, workers=2), base / "scenario_pool")
    pool = run_campaign_report(CampaignRequest(**common, workers=2, plots=False),
                               base / "pool")
    serial = run_campaign_report(CampaignRequest(**{**common, "n": 2}, serial=True,
                                                 plots=False), base / "serial")
    assert serial.summary["n_failed_runs"] == 0
    return base, dask.summary["n_failed_runs"], pool.summary["n_failed_runs"]


def _summary(path):
    return json.loads((path / "summary.json").read_text())


@pytest.mark.slow
def test_dask_campaign_writes_summary_and_plots(dask_and_pool_runs):
    base, n_failed, _ = dask_and_pool_runs
    assert n_failed == 0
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


@pytest.mark.slow
def test_pool_dask_and_serial_give_identical_runs(dask_and_pool_runs):
    base, _, n_failed = dask_and_pool_runs
    assert n_failed == 0
    dask_runs = _summary(base / "dask")["runs"]
    pool = _summary(base / "pool")
    assert pool["executor"] == "process"
    assert pool["runs"] == dask_runs  # same seeds, same digests and KPIs, bit for bit
    # and in this process, one by one (the first two seeds)
    assert _summary(base / "serial")["runs"] == dask_runs[:2]
    assert all(len(r["digest"]) == 64 for r in dask_runs)
    assert not (base / "pool" / "histograms.png").exists()


@pytest.mark.slow
def test_a_scenario_campaign_gives_the_same_runs_on_the_pool_and_on_dask(dask_and_pool_runs):
    base, _, _ = dask_and_pool_runs
    pool, dask = _summary(base / "scenario_pool"), _summary(base / "scenario_dask")
    assert (pool["executor"], dask["executor"]) == ("process", "dask")
    assert pool["scenario"].endswith("short.yaml") and pool["estimator"] == "kalman"
    assert pool["n_failed_runs"] == 0
    assert [r["seed"] for r in pool["runs"]] == [3, 4]
    assert pool["runs"] == dask["runs"]  # digests and KPIs, bit for bit
    assert pool["runs"][0]["digest"] != pool["runs"][1]["digest"]  # the seed replaced 99
    assert pool["t_end_s"] == 1.7 and pool["t_start_s"] == 1.5
    assert "--scenario" in pool["worst_runs"][0]["sil_command"]


def _campaign_script(repo_root, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(repo_root / "scripts" / "campaign.py"), *args],
                          capture_output=True, text=True, timeout=120, check=False)


@pytest.mark.parametrize(("extra", "match"), [
    (["-n", "0"], "argument -n: expected an integer >= 1, got '0'"),
    (["-n", "2", "--serial", "--local-cluster", "2"], "exclude each other"),
    (["-n", "2", "--local-cluster", "0"],
     "argument --local-cluster: expected an integer >= 1, got '0'"),
    (["-n", "2", "--t-end", "1.5"], "--t-end must lie in"),
], ids=["no-runs", "serial-and-cluster", "empty-cluster", "window"])
def test_cli_rejects_bad_arguments(repo_root, tmp_path, extra, match):
    result = _campaign_script(repo_root, *extra, "--controller", "mpc", "--out", str(tmp_path))
    assert result.returncode == 2
    assert match in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1  # one line, no usage block


def test_unreachable_scheduler_exits_2(repo_root, tmp_path):
    pytest.importorskip("distributed")
    result = _campaign_script(repo_root, "-n", "1", "--controller", "mpc", "--out",
                              str(tmp_path), "--scheduler", "tcp://127.0.0.1:9",
                              "--scheduler-timeout", "1", "--no-progress")
    assert result.returncode == 2
    assert "cannot reach the Dask scheduler" in result.stderr


def test_list_scenarios_and_an_unknown_scenario(repo_root, tmp_path):
    listed = _campaign_script(repo_root, "--list-scenarios")
    assert listed.returncode == 0
    assert "fast_throttle_up: " in listed.stdout and "nominal: " in listed.stdout
    bad = _campaign_script(repo_root, "-n", "1", "--controller", "pid", "--scenario", "nope",
                           "--out", str(tmp_path / "x"), "--no-progress")
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [bad.stderr.strip()]  # one line
    assert "scenario nope: not in the library" in bad.stderr
    missing = _campaign_script(repo_root, "-n", "1", "--out", str(tmp_path / "y"))
    assert missing.returncode == 2 and "required: --controller" in missing.stderr
