"""The scenario table (bench.scenario_report, scripts/scenarios.py).

On made-up results: which limit binds (the violated one with the largest relative
excess, else one every closed-loop controller touches), where the MPC holds and a
baseline does not (throughout, from 1.9 s), the rows of the table, the hold-rate
table of campaign summaries and the splice that keeps the hand-written text. The
script refuses an unknown scenario in one line with exit 2, and (slow) writes the
table of one scenario run in this process.
"""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import pytest

from lpre_controller.bench.campaign import RunResult, RunSpec
from lpre_controller.bench.scenario_report import (
    Case,
    TableRequest,
    binding_limit,
    format_table,
    hold_rate_table,
    mpc_holds_where_baselines_do_not,
    splice,
    table_specs,
)

_NAMES = ("MR_CC", "omega_O", "A_VGH", "rate_VGH")


def _result(controller: str, verified: float | None, violations: dict[str, Any] | None = None,
            margins: dict[str, float] | None = None) -> RunResult:
    viol = violations or {}
    kpis = {"constraints_verified_s": verified,
            "constraints_always_held": verified == 1.5 and not viol,
            "static_error_pct": {"p_CC": 0.01, "MR_CC": 0.02, "MR_GG": 0.03, "MR_PI": 0.04},
            "max_omega_H": 1.05, "max_omega_O": 1.12,
            "extras": {"violations": viol,
                       "min_margin_rel": {n: 0.1 for n in _NAMES} | (margins or {}),
                       "slack_steps": 3, "max_slack": 0.01, "rate_limited_steps": 2,
                       "closed_loop_steps": 150}}
    holds = verified is not None and verified <= 1.9
    return RunResult(spec=RunSpec(controller=controller, scenario="nominal"), kpis=kpis,
                     holds=holds, hold_from_s=1.9, digest="", solver={}, wall_s=1.0)


def _v(worst: float, rel: float, t: float = 1.6) -> dict[str, float]:
    return {"worst": worst, "worst_rel": rel, "t_worst_s": t, "first_s": 1.5, "last_s": t}


def _case(**rows: RunResult) -> Case:
    return Case("nominal", "made up", {k.replace("_", " + "): r for k, r in rows.items()})


def test_the_binding_limit_is_the_worst_violated_else_the_one_all_touch():
    case = _case(OL=_result("ol", 1.6, {"MR_CC": _v(0.1, 0.02)}),
                 PID=_result("pid", 1.7, {"omega_O": _v(0.03, 0.03)}),
                 LQR=_result("lqr", 1.5), MPC=_result("mpc", 1.5))
    assert binding_limit(case) == "omega_O"
    touched = {"A_VGH": 0.0, "rate_VGH": 1e-9}
    case = _case(OL=_result("ol", 1.5), PID=_result("pid", 1.5, margins=touched),
                 LQR=_result("lqr", 1.5, margins=touched), MPC=_result("mpc", 1.5, margins=touched))
    assert binding_limit(case) == "A_VGH"  # the smaller largest margin of the two touched
    case = _case(OL=_result("ol", 1.5), PID=_result("pid", 1.5, margins=touched),
                 LQR=_result("lqr", 1.5), MPC=_result("mpc", 1.5, margins=touched))
    assert binding_limit(case) is None  # the LQR does not touch it


def test_where_the_mpc_holds_and_a_baseline_does_not_by_both_criteria():
    early = _case(OL=_result("ol", 1.6, {"omega_O": _v(0.01, 0.01)}),
                  PID=_result("pid", 1.6, {"omega_O": _v(0.02, 0.02)}),
                  LQR=_result("lqr", 1.5), MPC=_result("mpc", 1.5))
    late = Case("late", "made up", {
        "PID": _result("pid", None, {"omega_O": _v(0.07, 0.06, 3.0)}),
        "LQR": _result("lqr", 1.88, {"omega_O": _v(0.07, 0.06)}),
        "MPC": _result("mpc", 1.68, {"omega_O": _v(0.07, 0.06)})})
    assert mpc_holds_where_baselines_do_not([early, late]) == [("nominal", ["PID"])]
    assert mpc_holds_where_baselines_do_not([early, late], from_s=1.9) == [("late", ["PID"])]


def test_the_table_has_a_row_per_controller_and_names_the_cases(tmp_path):
    case = _case(OL=_result("ol", 1.5), PID=_result("pid", 1.64, {"omega_O": _v(0.0344, 0.03,
                                                                                  1.5)}),
                 LQR=_result("lqr", 1.5), MPC=_result("mpc", 1.5), MPC_Kalman=_result("mpc", 1.5))
    text = format_table([case], "scripts/scenarios.py --out X", {}, tmp_path)
    assert text.startswith("Command: `scripts/scenarios.py --out X`")
    rows = [ln for ln in text.splitlines() if ln.startswith("| ")][1:]
    assert [r.split(" | ")[0] for r in rows] == ["| OL", "| PID", "| LQR", "| MPC",
                                                 "| MPC + Kalman"]
    assert "omega_O +0.0344 at 1.500 s" in rows[1] and "| 1.640 | yes |" in rows[1]
    assert "1.500 (throughout)" in rows[0] and "3 (max 0.01)" in rows[3]
    assert "Binding: **omega_O**" in text
    assert "throughout the analysed window where a baseline does not**: nominal (PID not)" in text


def test_table_specs_add_the_kalman_row_for_the_noisy_scenarios_on_their_seeds():
    specs = table_specs(TableRequest(scenarios=("nominal", "dispersed_fault_noisy")))
    rows = [(s.scenario, s.controller, s.estimator, s.seed) for s in specs]
    assert rows[:4] == [("nominal", c, "none", -1) for c in ("ol", "pid", "lqr", "mpc")]
    assert rows[-1] == ("dispersed_fault_noisy", "mpc", "kalman", 7)
    assert len(rows) == 9 and all(s.keep_trace for s in specs)


def test_hold_rate_table_reads_the_campaign_summaries(tmp_path):
    for ctrl, rate, bad in (("pid", 0.97, [11, 14, 54]), ("mpc", 1.0, [])):
        d = tmp_path / f"max_{ctrl}"
        d.mkdir()
        (d / "summary.json").write_text(json.dumps({
            "scenario": "maximum", "controller": ctrl, "estimator": "none", "n_runs": 100,
            "seed0": 0, "constraint_hold_rate": rate, "constraints_always_held_rate": 0.5,
            "seeds_not_holding": bad, "n_failed_runs": 0, "executor": "process",
            "wall_s": 99.0}))
    (tmp_path / "plain").mkdir()
    (tmp_path / "plain" / "summary.json").write_text(json.dumps({"controller": "mpc"}))
    lines = hold_rate_table(tmp_path).splitlines()
    assert len(lines) == 4  # header, rule, the two scenario campaigns (not the plain one)
    assert lines[2].startswith("| maximum | PID | 100 (0..99) | 0.97 | 0.50 | 11, 14, 54 |")
    assert lines[3].startswith("| maximum | MPC | 100 (0..99) | 1.00 | 0.50 | - |")


def test_splice_replaces_its_section_and_keeps_the_rest():
    doc = splice("# Title\n\nhand text\n", "table", "one")
    assert doc.startswith("# Title\n\nhand text\n\n<!-- generated: table begin -->\none\n")
    again = splice(doc + "\nafter\n", "table", "two")
    assert "one" not in again and "two" in again
    assert again.startswith("# Title\n\nhand text") and again.rstrip().endswith("after")
    assert splice(again, "hold rates", "h").count("<!-- generated:") == 4


def _script(repo_root, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(repo_root / "scripts" / "scenarios.py"), *args],
                          capture_output=True, text=True, timeout=300, check=False)


def test_the_script_refuses_an_unknown_scenario_in_one_line(repo_root, tmp_path):
    r = _script(repo_root, "--out", str(tmp_path / "s.md"), "--figures", str(tmp_path),
                "--scenario", "nope")
    assert r.returncode == 2
    assert r.stderr.strip().startswith("scenarios.py: scenario nope: not in the library")
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_the_script_writes_the_table_of_one_scenario(repo_root, tmp_path):
    out = tmp_path / "docs" / "scenarios.md"
    out.parent.mkdir()
    out.write_text("# Scenarios\n\nkept\n")
    r = _script(repo_root, "--out", str(out), "--figures", str(tmp_path / "img"), "--serial",
                "--scenario", "gg_ignition_late")
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert text.startswith("# Scenarios\n\nkept\n")
    assert "### gg_ignition_late" in text and text.count("| 1.500 (throughout) | yes |") == 4
    assert not list((tmp_path / "img").glob("*.png"))  # nothing binds there
