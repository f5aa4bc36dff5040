"""One scenario (`bench.scenario`) run in process with one controller, and scored.

`run_scenario(scenario, controller_kind, estimator=None, seed=None)` gives the
run and its KPIs:

* a point or a setpoint: `closed_loop.run_closed_loop` on the preprocessor's
  reference of the scenario's setpoint;
* a throttle profile: `schedule.run_scheduled` on a `ReferenceGrid` over the
  profile's range with the scenario's setpoint rate limit, as the throttle
  study builds it (`throttle_study.build_grid`, its grid step, schedule mode
  and re-linearisation step).

The controller is `registry.build_controller(kind, estimator=..., sensors=the
scenario's sensors)`, so it sees the measurements; the KPIs score the TRUE
state (`ClosedLoopRun.x`) on the one scoring path (`evaluation.scoring.score_run`)
from the later of the continuous phase's start (1.5 s) and the hand-over. A
throttle run is scored against the setpoint in force at its end (the last
plateau: static errors there; the limits do not depend on the setpoint), and
`kpis["throttle"]["plateaus"]` scores it per plateau of the reference in force
at each time (the rate-limited setpoint; `evaluation.scoring.plateaus_of`:
settling from the plateau's start, overshoot, static errors, limits).

Extras in the KPIs (`extras`): per violated limit its worst excess, when it
peaks and when it is last violated (`violations`); per limit the smallest margin
relative to its bound (`min_margin_rel`); the closed-loop steps whose solver
used more than SLACK_TOL of slack (`slack_steps`, the MPC's soft constraints;
`max_slack`) and the steps that
commanded a valve at its rate limit (`rate_limited_steps`).

`seed` replaces the scenario's dispersion seed (a campaign's run i: seed i);
the sensor noise stream follows it (`SensorModel`: run seed and sensor seed).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from lpre_controller.bench.campaign import reference_for, shared_scaling
from lpre_controller.bench.closed_loop import ClosedLoopRun, run_closed_loop
from lpre_controller.bench.operating_points import NOMINAL_SETPOINT, Setpoint4
from lpre_controller.bench.scenario import Scenario, load_scenario
from lpre_controller.bench.schedule import (
    ReferenceGrid,
    ReferenceSchedule,
    ScheduledRun,
    ThrottleProfile,
    run_scheduled,
)
from lpre_controller.registry import build_controller
from lpre_plant.evaluation.kpis import CONTINUOUS_PHASE_START_S, KpiWindow
from lpre_plant.evaluation.scoring import ScoredRun, command_rates, plateaus_of, score_run
from lpre_plant.model.limits import evaluate_limits

__all__ = ["run_scenario", "scenario_setpoint", "score_scenario_run", "SLACK_TOL",
           "BINDING_TOL", "window_start_s"]

#: A step "uses slack" when the solver's total slack (state-constraint and terminal
#: slacks, in the constrained quantities' units: fractions of nominal) exceeds this.
#: The MPC's soft terminal set takes 1e-7 to 1e-4 in most steps even on the nominal
#: engine (measured: median 1.5e-4 over 1.5-3 s); 1e-3 is the scale of the p_CC
#: static-error target (0.1 %), below which a slack moves nothing the KPIs show.
SLACK_TOL = 1e-3
#: A limit "binds" when its margin comes within this fraction of its bound's size (at
#: least 1): a command clipped to its rate or section limit lands within ~1e-14
#: relative; 1e-6 is far above rounding and far below any printed digit.
BINDING_TOL = 1e-6

_GRIDS: dict[tuple[tuple[float, float], ...], ReferenceGrid] = {}


def window_start_s(scenario: Scenario) -> float:
    """Where the KPIs of the scenario look from: the continuous phase's start (1.5 s,
    seed paper Sec. 4) or the hand-over if later."""
    return max(CONTINUOUS_PHASE_START_S, scenario.handover_s)


def scenario_setpoint(scenario: Scenario) -> Setpoint4:
    """The setpoint a run of scenario is scored against: its setpoint, or a throttle
    profile's demand at the run's end (the last plateau) at the nominal mixture ratios."""
    if scenario.throttle is not None:
        return (scenario.throttle.demand(scenario.t_end_s), *NOMINAL_SETPOINT[1:])
    return scenario.target_setpoint()


def _grid(profile: ThrottleProfile) -> ReferenceGrid:
    """The throttle study's grid for profile (solved once per process)."""
    from lpre_controller.bench.throttle_study import ThrottleStudy, build_grid

    key = profile.points
    if key not in _GRIDS:
        _GRIDS[key] = build_grid(ThrottleStudy().grid_step, profile)
    return _GRIDS[key]


def run_scenario(scenario: Scenario | str, controller_kind: str, estimator: str | None = None,
                 seed: int | None = None) -> tuple[ClosedLoopRun | ScheduledRun, dict[str, Any]]:
    """Run scenario (a Scenario, a library name or a path) with a controller of
    controller_kind (registry), fed the measurements directly (estimator None or
    "none") or through the Kalman filter ("kalman"); seed replaces the scenario's.
    Returns the run and its KPIs (module docstring)."""
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    if seed is not None:
        sc = dataclasses.replace(sc, seed=int(seed))
    controller = build_controller(controller_kind, estimator=estimator or "none",
                                  sensors=sc.sensors)
    run: ClosedLoopRun | ScheduledRun
    if sc.throttle is None:
        x_r, u_r = reference_for(sc.target_setpoint())
        config = sc.run_config(u_r)
        run = run_closed_loop(controller, x_r, u_r, config)
    else:
        from lpre_controller.bench.throttle_study import ThrottleStudy

        grid = _grid(sc.throttle)
        study = ThrottleStudy()
        _, u_start = grid.interpolate(sc.throttle.demand(sc.window_start_s))
        config = sc.run_config(u_start)
        schedule = ReferenceSchedule(grid, sc.throttle, rate_max_per_s=sc.throttle_rate_max_per_s,
                                     mode=study.mode, relinearise_dp=study.relin_dp)
        run = run_scheduled(controller, schedule, config, keep_integral=study.keep_integral)
    return run, score_scenario_run(sc, run)


def score_scenario_run(scenario: Scenario, run: ClosedLoopRun | ScheduledRun) -> dict[str, Any]:
    """The KPIs of a run of scenario on its true state, with the extras (module docstring)."""
    window = KpiWindow(t_start_s=window_start_s(scenario))
    scored = score_run(run.t, run.x, run.t_ctrl, run.u_cmd, scenario_setpoint(scenario),
                       shared_scaling(), window=window)
    kpis = scored.kpis.as_dict()
    kpis["extras"] = _extras(scored, run, window.t_start_s)
    if scenario.throttle is not None and isinstance(run, ScheduledRun):
        # the reference in force from each closed-loop tick: the rate-limited setpoint
        t_ref = np.asarray(run.t_ctrl)[len(run.t_ctrl) - len(run.p_cc_r):]
        setpoints = np.column_stack([run.p_cc_r, np.tile(NOMINAL_SETPOINT[1:],
                                                         (len(run.p_cc_r), 1))])
        per = plateaus_of(scored.aligned, t_ref, setpoints, shared_scaling(),
                          limits=scored.limits, window=window)
        kpis["throttle"] = {"plateaus": [pk.as_dict() for pk in per.plateaus],
                            "relinearisations": int(np.sum(run.relinearised))}
    return kpis


def _extras(scored: ScoredRun, run: ClosedLoopRun | ScheduledRun,
            t_from: float) -> dict[str, Any]:
    al = scored.aligned
    inside = al.t_s >= t_from
    t = al.t_s[inside]
    rep = evaluate_limits(al.x[inside], al.u[inside], shared_scaling(), scored.limits,
                          u_rate=None if al.u_rate is None else al.u_rate[inside])
    scale = np.maximum(1.0, np.where(np.isfinite(rep.upper[0]), np.abs(rep.upper[0]), 0.0))
    margin = np.min(rep.margin, axis=0) / scale
    violations: dict[str, Mapping[str, float]] = {}
    for j, name in enumerate(rep.names):
        v = rep.violation[:, j]
        if np.any(v > 0.0):
            bad = np.flatnonzero(v > 0.0)
            violations[name] = {"worst": float(v.max()), "worst_rel": float(v.max() / scale[j]),
                                "t_worst_s": float(t[int(np.argmax(v))]),
                                "first_s": float(t[bad[0]]), "last_s": float(t[bad[-1]])}
    closed = np.asarray(run.t_ctrl) >= t_from
    statuses = [s for s, c in zip(run.status, closed, strict=True) if c]
    lim = scored.limits
    rates = np.abs(command_rates(run.t_ctrl, run.u_cmd))[closed]
    at_rate = np.any(rates >= np.asarray(lim.u_rate_max) * (1.0 - BINDING_TOL), axis=1)
    return {"violations": violations,
            "min_margin_rel": {n: float(m) for n, m in zip(rep.names, margin, strict=True)},
            "slack_steps": int(sum(s.slack > SLACK_TOL for s in statuses)),
            "max_slack": float(max((s.slack for s in statuses), default=0.0)),
            "rate_limited_steps": int(np.sum(at_rate)),
            "closed_loop_steps": len(statuses)}
