"""The tuned PID and LQR of config/controller.yaml on the nominal engine, in process:
their static errors at the three operating points (docs/controllers.md, "Tuning the
baselines") and their anti-windup with a valve held at a bound for 0.3 s."""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest

from lpre_controller.bench.closed_loop import run_closed_loop
from lpre_controller.bench.operating_points import OPERATING_POINTS
from lpre_controller.bench.tuning import point_references
from lpre_controller.registry import build_controller
from lpre_plant.evaluation.scoring import score_run
from lpre_plant.model.run_config import RunConfig

#: Static errors p_CC, MR_CC, MR_GG, MR_PI [%] at 3 s, as docs/controllers.md and
#: docs/results.md give them (scripts/compare.py prints the same to 3 decimals).
DOCUMENTED = {  # with the bumpless hand-over at 1.5 s (docs/controllers.md)
    ("pid", "nominal"): (0.003, 0.002, 0.001, 0.002),
    ("pid", "minimum"): (0.019, 0.006, 0.004, 0.006),
    ("pid", "maximum"): (0.002, 0.001, 0.003, 0.001),
    ("lqr", "nominal"): (0.001, 0.003, 0.004, 0.003),
    ("lqr", "minimum"): (0.015, 0.032, 0.041, 0.031),
    ("lqr", "maximum"): (0.008, 0.013, 0.016, 0.010),
}
QUANTITIES = ("p_CC", "MR_CC", "MR_GG", "MR_PI")

#: Anti-windup: A_VGH (the p_CC loop's valve) held at 0.9 u_r from 2.0 s to 2.3 s at the
#: nominal point; the largest p_CC above p_CC_r after the release [%] (documented figure).
HOLD_S = (2.0, 2.3)
VGH = 2
#: The PID's integrators move by less than this while the valve stays at its bound.
INTEGRATOR_GROWTH_PID = 0.15
OVERSHOOT_AFTER_RELEASE_PCT = {"pid": 0.05, "lqr": 0.05}


@cache
def _references():
    return point_references()


def _run(kind, point, before_step=None, t_end_s=3.0):
    refs, scaling = _references()
    ref = refs[point]
    ctrl = build_controller(kind)
    run = run_closed_loop(ctrl, ref.x_r, ref.u_r,
                          RunConfig(start_sections=tuple(ref.u_r), t_end_s=t_end_s),
                          before_step=None if before_step is None else before_step(ctrl))
    return ctrl, run, scaling


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "point"), list(DOCUMENTED), ids=lambda v: str(v))
def test_tuned_baseline_gives_the_documented_static_errors(kind, point):
    _, run, scaling = _run(kind, point)

    kpis = score_run(run.t, run.x, run.t_ctrl, run.u_cmd, OPERATING_POINTS[point],
                     scaling).kpis

    got = [kpis.static_error_pct[q] for q in QUANTITIES]
    assert got == pytest.approx(DOCUMENTED[(kind, point)], abs=6e-4)
    assert max(got) <= 0.1  # the target for every tracked quantity
    assert kpis.constraints_verified_s is not None and kpis.constraints_verified_s <= 1.9


def _holding_vgh(log):
    def factory(ctrl):
        free = {}

        def hook(k, t):
            if abs(t - HOLD_S[0]) < 1e-9:
                free["inputs"] = ctrl.inputs
                u_max = ctrl.inputs.u_max.copy()
                u_max[VGH] = 0.9 * ctrl.u_r[VGH]
                ctrl.inputs = dataclasses.replace(ctrl.inputs, u_max=u_max)
            if abs(t - HOLD_S[1]) < 1e-9:
                ctrl.inputs = free["inputs"]
            log.append((t, np.array(getattr(ctrl, "_integ", None) if ctrl.name == "pid"
                                    else ctrl.integral_state)))
        return hook
    return factory


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["pid", "lqr"])
def test_a_valve_held_at_its_bound_for_0_3_s_winds_nothing_up(kind):
    log = []

    _, run, _ = _run(kind, "nominal", _holding_vgh(log), t_end_s=3.5)

    t = np.array([t for t, _ in log])
    integ = np.array([v for _, v in log])
    t_cmd, u_cmd = np.asarray(run.t_ctrl), np.asarray(run.u_cmd)
    held = (t_cmd >= HOLD_S[0] + 0.1) & (t_cmd < HOLD_S[1])
    refs, _ = _references()
    assert u_cmd[held, VGH] == pytest.approx(0.9 * refs["nominal"].u_r[VGH])  # saturated
    during = (t >= HOLD_S[0] + 0.1) & (t < HOLD_S[1])  # the valve at its bound
    grow = np.abs(integ[during] - integ[during][0]).max()
    if kind == "lqr":  # conditional integration: frozen while a channel is clipped
        assert grow == 0.0
    else:  # back-calculation: the integrators settle where the bound leaves them
        assert grow < INTEGRATOR_GROWTH_PID
    p_cc = run.x[:, 2]
    after = run.t >= HOLD_S[1]
    assert 100.0 * (p_cc[after].max() - 1.0) <= OVERSHOOT_AFTER_RELEASE_PCT[kind]
    assert abs(p_cc[-1] - 1.0) < 1e-3  # and it has recovered by 3.5 s

