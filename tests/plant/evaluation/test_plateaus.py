"""A run whose reference moves, scored per plateau (lpre_plant.evaluation.plateaus and
scoring.score_plateaus), from a keyed recording written with the bench's own writer.

The synthetic throttle run (toy scaling: a state of ones is on the nominal mixture
ratios) has three plateaus of p_CC_r and a ramp between the last two:

* A, p_CC_r 1.0 from the window's start 1.5 s (stamped 1.25 s) to 2.0 s: p_CC starts
  5 % high and decays with TAU onto the reference;
* B, 0.8 from 2.0 s to 2.6 s (re-stamped with the same values every 0.1 s, and a
  reference the controller refused at 2.35 s): p_CC starts 2 % low and decays onto
  0.8 (1 + E_B), i.e. an undershoot of 2 % and a static error of E_B;
* a ramp of three 20 ms references (0.85, 0.90, 0.95), where omega_H breaks its
  limit;
* C, 1.1 from 2.66 s to the end 3.2 s: p_CC starts 3 % high and decays onto
  1.1 (1 - E_C), with the chamber's oxygen flow 0.1 % high.

Each expected value is worked out by hand in the test that checks it.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from kpi_signals import I_PCC, I_VCO, I_WH, toy_scaling
from lpre_plant.errors import KpiError
from lpre_plant.evaluation.plateaus import (
    MIN_PLATEAU_S,
    ReferenceHistory,
    reference_segments,
)
from lpre_plant.evaluation.recorded_run import load_run
from lpre_plant.evaluation.report import (
    format_plateau_table,
    kpis_document,
    report_from_arrays,
    report_recording,
)
from lpre_plant.evaluation.scoring import score_plateaus, score_run
from lpre_plant.graph import contract as itf
from lpre_plant.recording.reader import LEGACY_STATUS_NAMES

SCALING = toy_scaling()
TAU = 0.02  # [s] of every decay
E_B, E_C = 0.002, 0.001
T_END = 3.2
#: (stamp [s], p_CC_r) of every reference published, in order; REFUSED never used.
REFERENCES = [(1.25, 1.0), (2.0, 0.8), (2.1, 0.8), (2.2, 0.8), (2.3, 0.8), (2.35, 0.5),
              (2.4, 0.8), (2.5, 0.8), (2.6, 0.85), (2.62, 0.9), (2.64, 0.95), (2.66, 1.1)]
REFUSED = 2.35


def _ref(p: float) -> np.ndarray:
    x_r = np.ones(17)
    x_r[I_PCC] = p
    return x_r


def _state(t: float) -> np.ndarray:
    x = np.ones(12)
    if t < 2.0:  # A
        x[I_PCC] = 1.0 + 0.05 * math.exp(-(t - 1.5) / TAU)
    elif t < 2.6:  # B
        x[I_PCC] = 0.8 * (1 + E_B) + (0.98 * 0.8 - 0.8 * (1 + E_B)) * math.exp(-(t - 2.0) / TAU)
    elif t < 2.66:  # the ramp
        x[I_PCC] = 0.8 + (t - 2.6) / 0.06 * 0.3
        x[I_WH] = 1.2  # above omega_max = 1.13
    else:  # C
        x[I_PCC] = 1.1 * (1 - E_C) + (1.03 * 1.1 - 1.1 * (1 - E_C)) * math.exp(-(t - 2.66) / TAU)
        x[I_VCO] = 1.001
    return x


def _messages(*, restamped=True, refused=True, status_names=itf.CONTROLLER_STATUS_NAMES,
              references=REFERENCES):
    refs = [(t, p) for t, p in references if (restamped or p != 0.8 or t == 2.0)
            and (refused or t != REFUSED)]
    pending = list(refs)
    used = None
    for k in range(round((T_END - 1.5) / 0.001) + 1):
        t = round(1.5 + 0.001 * k, 9)
        while pending and pending[0][0] <= t + 1e-12:
            stamp, p = pending.pop(0)
            yield itf.TOPIC_REFERENCE, stamp, _ref(p), None
            if stamp != REFUSED:
                used = stamp  # the controller takes it at its next step
        if k % 10 == 0:
            yield itf.TOPIC_SECTIONS_CMD, t, np.ones(5), None
            status = np.zeros(len(status_names))
            if "reference_t" in status_names:
                status[status_names.index("reference_t")] = used
            if "phase" in status_names:
                status[status_names.index("phase")] = float(t >= 1.52)
            yield itf.TOPIC_CONTROLLER_STATUS, t, status, status_names
        yield itf.TOPIC_STATE, t, _state(t), None


@pytest.fixture(scope="module")
def throttle_run(tmp_path_factory, write_signed):
    return write_signed(tmp_path_factory.mktemp("throttle") / "run.mcap", _messages())


def _report(path, out=None):
    return report_from_arrays(load_run(path, SCALING), SCALING, out_dir=out)


def test_the_references_in_force_are_cut_into_plateaus_and_ramp_steps(throttle_run):
    """Re-stamped equal references are one segment, the refused one is none: A, B, the
    three 20 ms ramp steps, C; the three long ones are the plateaus."""
    scores = _report(throttle_run).plateau_scores
    assert scores is not None and scores.moving
    spans = [(s.t_from_s, s.t_to_s) for s in scores.segments]
    np.testing.assert_allclose(spans, [(1.5, 2.0), (2.0, 2.6), (2.6, 2.62), (2.62, 2.64),
                                       (2.64, 2.66), (2.66, T_END)], atol=1e-12)
    np.testing.assert_allclose([s.setpoint[0] for s in scores.segments],
                               [1.0, 0.8, 0.85, 0.9, 0.95, 1.1])
    assert [(p.t_from_s, p.setpoint["p_CC_r"]) for p in scores.plateaus] == [
        pytest.approx((1.5, 1.0)), pytest.approx((2.0, 0.8)), pytest.approx((2.66, 1.1))]
    assert scores.min_length_s == MIN_PLATEAU_S
    assert all(p.setpoint["MR_PI_r"] == pytest.approx(5.25) for p in scores.plateaus)


def test_settling_from_each_plateaus_start_and_overshoot_in_the_direction_moved(throttle_run):
    a, b, c = _report(throttle_run).plateaus
    # A: p - 1 = 0.05 e^(-s/TAU) enters the 1 % band at s = TAU ln(0.05 / 0.01)
    assert a.settling_from_start_s == pytest.approx(TAU * math.log(5.0), abs=2e-5)
    assert (a.overshoot_direction, a.overshoot_pct) == ("up", pytest.approx(5.0))
    # B: p - 0.8 = 0.8 E_B - 0.0176 e^(-s/TAU) is above -0.008 from
    # s = TAU ln(0.0176 / 0.0096); 2 % under (down), though 0.2 % above at the end
    assert b.settling_from_start_s == pytest.approx(TAU * math.log(0.0176 / 0.0096), abs=2e-5)
    assert (b.overshoot_direction, b.overshoot_pct) == ("down", pytest.approx(2.0))
    assert b.kpis.overshoot_pct == pytest.approx(100 * E_B, rel=1e-6)
    # C: p - 1.1 = -1.1 E_C + 0.0341 e^(-s/TAU) is below 0.011 from s = TAU ln(0.0341/0.0121)
    assert c.settling_from_start_s == pytest.approx(TAU * math.log(0.0341 / 0.0121), abs=2e-5)
    assert (c.overshoot_direction, c.overshoot_pct) == ("up", pytest.approx(3.0))


def test_static_errors_over_each_plateaus_last_window(throttle_run):
    a, b, c = _report(throttle_run).plateaus
    assert a.static_error_pct["p_CC"] == pytest.approx(0.0, abs=1e-6)  # e^(-20) left
    assert b.static_error_pct["p_CC"] == pytest.approx(100 * E_B, rel=1e-6)
    assert b.final_mean["p_CC"] == pytest.approx(0.8 * (1 + E_B), rel=1e-9)
    assert c.static_error_pct["p_CC"] == pytest.approx(100 * E_C, rel=1e-6)
    # C's oxygen flow 0.1 % high: MR_CC 6.006 (0.1 %), MR_PI (102.102 + 3) / 20 = 5.2551
    assert c.static_error_pct["MR_CC"] == pytest.approx(0.1, rel=1e-9)
    assert c.static_error_pct["MR_PI"] == pytest.approx(0.0051 / 5.25 * 100, rel=1e-9)
    for p in (a, b):
        for key in ("MR_CC", "MR_GG", "MR_PI"):
            assert p.static_error_pct[key] == pytest.approx(0.0, abs=1e-12)
    assert c.static_error_pct["MR_GG"] == pytest.approx(0.0, abs=1e-12)


def test_a_ramps_violation_is_in_no_plateau_but_in_the_whole_run(throttle_run):
    report = _report(throttle_run)
    assert all(p.constraints_held for p in report.plateaus)
    assert all(p.max_omega["omega_H"] == pytest.approx(1.0) for p in report.plateaus)
    whole = report.kpis
    # omega_H = 1.2 on the 60 samples 2.600 .. 2.659 s, each standing for 1 ms
    assert whole.time_violated_s["omega_H"] == pytest.approx(0.060, abs=1e-9)
    assert whole.worst_violation["omega_H"] == pytest.approx(0.07)
    assert whole.max_omega["omega_H"] == pytest.approx(1.2)
    # the margin goes from -0.07 at 2.659 s to 0.13 at 2.660 s: zero 0.35 ms after 2.659 s
    assert whole.constraints_verified_s == pytest.approx(2.659 + 0.001 * 0.07 / 0.2, abs=1e-9)


def test_the_whole_run_is_still_scored_against_the_last_reference(throttle_run):
    run = load_run(throttle_run, SCALING)
    report = report_from_arrays(run, SCALING)
    assert report.kpis.setpoint["p_CC_r"] == pytest.approx(1.1)
    before = score_run(run.t_x_s, run.x, run.t_u_s, run.u, run.setpoint, SCALING)
    assert report.kpis == before.kpis


def _check_document(doc):
    assert doc["reference_segments"] == {"count": 6, "plateaus": 3,
                                         "min_plateau_s": MIN_PLATEAU_S,
                                         "between_plateaus_s": pytest.approx(0.06)}
    assert [p["t_from_s"] for p in doc["plateaus"]] == pytest.approx([1.5, 2.0, 2.66])
    b = doc["plateaus"][1]
    assert b["setpoint"] == {"p_CC_r": 0.8, "MR_PI_r": 5.25, "MR_CC_r": 6.0, "MR_GG_r": 1.0}
    assert b["settled"] and b["constraints_held"] and b["violated"] == {}
    assert b["overshoot_direction"] == "down"
    assert list(b["static_error_pct"]) == ["p_CC", "MR_CC", "MR_GG", "MR_PI"]
    assert doc["events"] == [{"t_s": 1.52, "label": "hand-over"}]


def test_the_kpis_document_and_the_table_carry_the_plateaus(throttle_run):
    run = load_run(throttle_run, SCALING)
    report = report_from_arrays(run, SCALING)
    doc = kpis_document(report.kpis, run.source, report.events, report.plateau_scores)
    _check_document(json.loads(json.dumps(doc, allow_nan=False)))
    table = format_plateau_table(report.plateaus).splitlines()
    assert len(table) == 2 + 3 and table[0].startswith("| plateau [s]")
    assert "| 2.000-2.600 " in table[3] and "2.00 (down)" in table[3] and "| held " in table[3]


@pytest.mark.slow  # the plots: about 8 s
def test_kpis_json_of_a_throttle_run_holds_the_plateaus(throttle_run, tmp_path):
    report_recording(throttle_run, SCALING, tmp_path / "out")
    _check_document(json.loads((tmp_path / "out" / "kpis.json").read_text()))


def test_a_status_without_reference_t_cuts_at_the_reference_stamps(
        throttle_run, tmp_path, write_signed):
    """Without the refused reference (which only the status's reference_t can tell),
    the stamps give the plateaus the controller's steps give."""
    path = write_signed(tmp_path / "legacy.mcap",
                        _messages(refused=False, status_names=LEGACY_STATUS_NAMES))
    legacy = _report(path).plateaus
    assert [p.as_dict() for p in legacy] == [p.as_dict() for p in _report(throttle_run).plateaus]


def test_the_in_process_path_scores_the_same_plateaus(throttle_run):
    """score_plateaus on plain arrays, the setpoint each control tick tracked."""
    run = load_run(throttle_run, SCALING)
    t_ctrl = run.t_u_s
    p_r = np.select([t_ctrl < 2.0, t_ctrl < 2.6, t_ctrl < 2.62, t_ctrl < 2.64, t_ctrl < 2.66],
                    [1.0, 0.8, 0.85, 0.9, 0.95], 1.1)
    setpoints = np.column_stack([p_r, np.tile([5.25, 6.0, 1.0], (len(t_ctrl), 1))])
    scores = score_plateaus(run.t_x_s, run.x, run.t_u_s, run.u, t_ctrl, setpoints, SCALING)
    recorded = _report(throttle_run).plateaus
    assert len(scores.segments) == 6
    for got, want in zip(scores.plateaus, recorded, strict=True):
        assert got.t_from_s == pytest.approx(want.t_from_s, abs=1e-9)
        assert got.static_error_pct["p_CC"] == pytest.approx(want.static_error_pct["p_CC"],
                                                             rel=1e-6, abs=1e-9)
        assert got.settling_from_start_s == pytest.approx(want.settling_from_start_s,
                                                          abs=1e-9)


def test_segments_merge_equal_references_and_drop_superseded_ones():
    history = ReferenceHistory(np.array([0.0, 1.0, 1.0, 2.0, 2.5, 3.0]),
                               np.array([[1.0, 5.25, 6.0, 1.0], [0.9, 5.25, 6.0, 1.0],
                                         [0.8, 5.25, 6.0, 1.0], [0.8, 5.25, 6.0, 1.0],
                                         [0.8 * (1 + 1e-12), 5.25, 6.0, 1.0],
                                         [0.8, 5.25, 6.0, 1.1]]))
    segments = reference_segments(history, 0.5, 4.0)
    # 0.9 is superseded at its own stamp; 0.8 re-stamped (and re-solved to 1e-12) is one
    assert [(s.t_from_s, s.t_to_s) for s in segments] == [(0.5, 1.0), (1.0, 3.0), (3.0, 4.0)]
    assert reference_segments(history, 4.0, 4.0) == ()
    # a first reference stamped after the window's start covers the start too
    late = ReferenceHistory(np.array([2.0]), np.array([[1.0, 5.25, 6.0, 1.0]]))
    assert [(s.t_from_s, s.t_to_s) for s in reference_segments(late, 1.5, 3.0)] == [(1.5, 3.0)]


@pytest.mark.parametrize(("t", "sp", "match"), [
    ([1.0, 0.5], [[1.0, 5.25, 6.0, 1.0]] * 2, "must not decrease"),
    ([1.0], [[1.0, 5.25, 6.0]], r"\(K, 4\) setpoints"),
    ([math.nan], [[1.0, 5.25, 6.0, 1.0]], "non-finite"),
])
def test_a_bad_reference_history_is_refused(t, sp, match):
    with pytest.raises(KpiError, match=match):
        ReferenceHistory(np.array(t), np.array(sp))


@pytest.mark.parametrize("restamped", [False, True], ids=["once", "re-stamped"])
def test_a_run_with_one_reference_has_no_plateaus_and_its_whole_run_kpis(
        tmp_path, write_signed, restamped):
    """One reference (also when re-published every 0.1 s with the same values) is one
    segment: no "plateaus" in kpis.json, and the whole-run KPIs are score_run's."""
    refs = [(1.25, 1.0)] + ([(round(1.6 + 0.1 * k, 9), 1.0) for k in range(16)]
                            if restamped else [])
    path = write_signed(tmp_path / "one.mcap", _messages(references=refs))
    run = load_run(path, SCALING)
    report = report_from_arrays(run, SCALING)
    assert report.plateau_scores is None and report.plateaus == ()
    doc = kpis_document(report.kpis, run.source, report.events, report.plateau_scores)
    assert "plateaus" not in doc and "reference_segments" not in doc
    before = score_run(run.t_x_s, run.x, run.t_u_s, run.u, run.setpoint, SCALING)
    assert report.kpis == before.kpis
    assert run.source["reference_t"] == refs[-1][0]
