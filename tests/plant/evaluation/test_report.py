"""The report of a run (lpre_plant.evaluation.report): kpis.json, the plots, the KPI table,
and scripts/report.py's exit status for a missing recording."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from kpi_signals import I_PCC, I_WH, NOMINAL, commanded_run, on_setpoint_run, toy_scaling
from lpre_plant.evaluation.kpis import STATIC_ERROR_KEYS, compute_kpis
from lpre_plant.evaluation.plots import PLOT_NAMES
from lpre_plant.evaluation.report import format_table, report_from_arrays
from lpre_plant.evaluation.scoring import score_run
from lpre_plant.model.scaling import Scaling


@pytest.fixture(scope="module")
def scaling() -> Scaling:
    return toy_scaling()


def test_report_scores_on_the_scoring_path_and_writes_nothing_without_a_folder(scaling):
    run = commanded_run()
    r = report_from_arrays(run, scaling, check_rates=False)
    scored = score_run(run.t_x_s, run.x, run.t_u_s, run.u, run.setpoint, scaling,
                       check_rates=False)
    assert r.kpis == scored.kpis
    assert r.files == ()


def test_report_writes_kpis_json_and_the_plots(scaling, tmp_path):
    r = report_from_arrays(commanded_run(), scaling, out_dir=tmp_path / "run",
                           check_rates=False)
    names = sorted(p.name for p in r.files)
    assert names == sorted(["kpis.json"] + [f"{n}.png" for n in PLOT_NAMES])
    doc = json.loads((tmp_path / "run" / "kpis.json").read_text())
    assert {"settling_time_s", "overshoot_pct", "constraints_verified_s"} <= doc.keys()
    assert list(doc["static_error_pct"]) == list(STATIC_ERROR_KEYS)
    assert doc["source"] == {"check_rates": False, "samples": 1501}
    for path in r.files:
        if path.suffix == ".png":
            assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", path.name


def test_kpi_table_says_what_is_undefined(scaling):
    t, x, u = on_setpoint_run()
    x[:, I_PCC] = 1.02
    x[-10:, I_WH] = 1.2
    table = format_table(compute_kpis(t, x, u, scaling, NOMINAL))
    assert "| Settling time (99 %)" in table and "not settled" in table
    assert "violated at end" in table and "worst violation omega_H" in table


def test_report_cli_missing_recording_exits_2(repo_root, tmp_path):
    result = subprocess.run([sys.executable, str(repo_root / "scripts" / "report.py"),
                             str(tmp_path / "absent.mcap")], capture_output=True, text=True,
                            timeout=120, check=False)
    assert result.returncode == 2
    assert "no such recording" in result.stderr
