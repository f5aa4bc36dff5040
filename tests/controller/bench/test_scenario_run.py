"""Scenarios run in process (bench.scenario_run) and in campaigns (RunSpec.scenario).

* the nominal scenario gives the run and KPIs of the plain nominal campaign run, bit
  for bit (the two paths build the same RunConfig and score the same way);
* `seed` replaces the scenario's seed, and the run is the scenario file with that seed;
* with noisy sensors the controller acts on y, the KPIs score the true state, and the
  Kalman estimator changes the commands;
* a throttle scenario runs on the schedule, is scored against its last plateau and
  carries the throttle study's per-plateau measures;
* fast_throttle_up: the PID and the LQR pass omega_O's bound in the window, the MPC
  holds every limit throughout (the case docs/scenarios.md reports).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lpre_controller.bench.campaign import RunSpec, digest, run_one, shared_scaling
from lpre_controller.bench.scenario import load_scenario, scenario_from_mapping
from lpre_controller.bench.scenario_run import run_scenario, scenario_setpoint
from lpre_plant.evaluation.scoring import score_run

SHORT = {"description": "a short test window", "point": "nominal", "handover_s": 1.5,
         "t_end_s": 1.65}


def _short(**kw):
    return scenario_from_mapping({**SHORT, **kw}, "test")


@pytest.mark.slow
def test_the_nominal_scenario_is_the_plain_nominal_run():
    plain = run_one(RunSpec(controller="mpc"))
    scen = run_one(RunSpec(controller="mpc", scenario="nominal", seed=-1))
    assert plain.ok and scen.ok
    assert scen.digest == plain.digest
    assert plain.kpis is not None and scen.kpis is not None
    for key, value in plain.kpis.items():
        assert scen.kpis[key] == value, key
    assert scen.kpis["extras"]["violations"] == {}


@pytest.mark.slow
def test_seed_replaces_the_scenarios_seed():
    three = _short(seed=3)
    run_a, kpis_a = run_scenario(three, "pid")
    run_b, _ = run_scenario(_short(seed=-1), "pid", seed=3)
    np.testing.assert_array_equal(run_a.x, run_b.x)
    run_c, _ = run_scenario(three, "pid", seed=4)
    assert digest(run_c.x) != digest(run_a.x)
    assert kpis_a["extras"]["closed_loop_steps"] == 15


@pytest.mark.slow
def test_noisy_sensors_reach_the_controller_and_the_kpis_score_the_true_state():
    noisy = _short(sensors={"preset": "bench_class", "seed": 2})
    run, kpis = run_scenario(noisy, "mpc")
    assert run.y is not None and np.max(np.abs(run.y - run.x)) > 1e-3
    truth = score_run(run.t, run.x, run.t_ctrl, run.u_cmd, scenario_setpoint(noisy),
                      shared_scaling()).kpis.as_dict()
    assert kpis["static_error_pct"] == truth["static_error_pct"]
    assert kpis["max_omega_O"] == truth["max_omega_O"]
    ideal, _ = run_scenario(dataclasses.replace(noisy, sensors=load_scenario("nominal").sensors),
                            "mpc")
    assert np.max(np.abs(run.u_cmd - ideal.u_cmd)) > 1e-6
    filtered, _ = run_scenario(noisy, "mpc", estimator="kalman")
    np.testing.assert_array_equal(filtered.y[0], run.y[0])  # same sensors, same first sample
    assert np.max(np.abs(filtered.u_cmd - run.u_cmd)) > 1e-6


def test_a_throttle_scenario_runs_on_the_schedule_and_is_scored_on_its_last_plateau():
    sc = scenario_from_mapping({
        "description": "a short step", "handover_s": 1.5, "t_end_s": 2.0,
        "throttle": {"points": [[1.5, 1.0], [1.6, 1.0], [1.6, 1.1], [2.0, 1.1]],
                     "rate_max_per_s": 5.0}}, "test")
    run, kpis = run_scenario(sc, "lqr")
    assert kpis["setpoint"]["p_CC_r"] == 1.1
    p_ref = np.asarray(run.p_cc_r)
    assert p_ref[0] == 1.0 and p_ref[-1] == pytest.approx(1.1)
    # the setpoint moves at the scenario's rate: 0.05 per 10 ms step at most
    assert np.max(np.diff(p_ref)) <= 5.0 * 0.01 + 1e-12
    assert run.x[-1, 2] > 1.05  # p_CC followed
    plateaus = kpis["throttle"]["plateaus"]
    # the first 0.1 s at 1.0 is too short to be a plateau (MIN_PLATEAU_S, 0.3 s)
    assert [p["setpoint"]["p_CC_r"] for p in plateaus] == [pytest.approx(1.1)]
    # 0.05 per 10 ms step: 1.05 at 1.60 s (the step from 1.59 s), 1.1 from 1.61 s
    assert plateaus[0]["t_from_s"] == pytest.approx(1.61)


@pytest.mark.slow
def test_fast_throttle_up_the_mpc_holds_the_speed_bound_the_pid_and_lqr_pass():
    held = {}
    for kind in ("pid", "lqr", "mpc"):
        _, kpis = run_scenario("fast_throttle_up", kind)
        held[kind] = kpis
    for kind in ("pid", "lqr"):
        assert held[kind]["max_omega_O"] > 1.13
        assert "omega_O" in held[kind]["extras"]["violations"]
        assert not held[kind]["constraints_always_held"]
    assert held["mpc"]["constraints_always_held"]
    assert held["mpc"]["max_omega_O"] <= 1.13
