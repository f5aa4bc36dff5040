"""Reference scheduling for throttling: profile, grid, rate-limited schedule, the loop."""

from __future__ import annotations

import numpy as np
import pytest

from lpre_controller.bench.schedule import (
    ReferenceGrid,
    ReferenceSchedule,
    ScheduleError,
    ThrottleProfile,
    default_profile,
    run_scheduled,
)
from lpre_controller.errors import ControllerError

# --- profile ---------------------------------------------------------------------


@pytest.mark.parametrize(("t", "expected"), [
    (0.0, 1.0), (3.0, 1.0), (3.5, 0.85), (4.0, 0.7), (4.99, 0.7), (5.0, 1.2), (6.0, 1.2),
    (9.0, 1.2),
], ids=["before", "ramp-start", "mid-ramp", "ramp-end", "before-step", "step", "after-step",
        "after-end"])
def test_profile_demand(t, expected):
    prof = ThrottleProfile(((3.0, 1.0), (4.0, 0.7), (5.0, 0.7), (5.0, 1.2), (6.0, 1.2)))
    assert prof.demand(t) == pytest.approx(expected)


def test_profile_plateaus_and_range():
    prof = default_profile()
    assert prof.p_range == (0.7, 1.2)
    assert [p for _, _, p in prof.plateaus()] == [0.7, 1.2, 1.0]


@pytest.mark.parametrize(("points", "match"), [
    ((), "at least one"),
    (((2.0, 1.0), (1.0, 0.8)), "must not decrease"),
    (((1.0, 1.0), (1.0, 0.8), (1.0, 0.9)), "at most two"),
    (((1.0, -1.0),), "p_cc > 0"),
    (((1.0, float("nan")),), "finite"),
], ids=["empty", "decreasing", "triple-step", "negative", "nan"])
def test_profile_errors(points, match):
    with pytest.raises(ScheduleError, match=match):
        ThrottleProfile(points)


def test_schedule_error_is_a_value_error():
    assert issubclass(ScheduleError, ControllerError) and issubclass(ScheduleError, ValueError)


# --- grid ------------------------------------------------------------------------


def _toy_grid() -> ReferenceGrid:
    """References linear in p plus a kink, so interpolation is checkable by hand."""
    p = np.array([0.7, 0.8, 1.0, 1.2])
    x = np.outer(p, np.ones(12)) + np.array([0.0, 0.05, 0.0, 0.1])[:, None]
    u = np.outer(p ** 2, np.ones(5))
    return ReferenceGrid(p, x, u)


def test_grid_interpolates_linearly_and_is_exact_at_nodes():
    g = _toy_grid()
    for k, p in enumerate(g.p_cc):
        x, u = g.interpolate(float(p))
        assert np.array_equal(x, g.x_r[k]) and np.array_equal(u, g.u_r[k])
    x, u = g.interpolate(0.9)
    assert np.allclose(x, 0.5 * (g.x_r[1] + g.x_r[2]))
    assert np.allclose(u, 0.5 * (g.u_r[1] + g.u_r[2]))


@pytest.mark.parametrize(("p", "node"), [(0.7, 0), (0.74, 0), (0.76, 1), (0.9, 1), (1.11, 3)],
                         ids=["node", "below-mid", "above-mid", "tie-lower", "top"])
def test_grid_nearest(p, node):
    assert _toy_grid().nearest(p) == node


@pytest.mark.parametrize("p", [0.69, 1.21], ids=["below", "above"])
def test_grid_refuses_outside(p):
    with pytest.raises(ScheduleError, match="outside the grid"):
        _toy_grid().interpolate(p)


@pytest.mark.parametrize(("p", "x_rows", "match"), [
    ([1.0, 0.9], 2, "increasing"),
    ([0.9, 1.0], 3, r"x_r \(2, 12\)"),
], ids=["unsorted", "shape"])
def test_grid_errors(p, x_rows, match):
    with pytest.raises(ScheduleError, match=match):
        ReferenceGrid(np.array(p), np.ones((x_rows, 12)), np.ones((2, 5)))


def test_grid_from_solver_reports_an_infeasible_node():
    def solve(sp):
        if sp[0] > 1.1:
            raise ValueError("no admissible equilibrium")
        return type("Ref", (), {"x_r": np.full(12, sp[0]), "u_r": np.full(5, sp[0])})()

    g = ReferenceGrid.from_solver(solve, [1.0, 0.8])
    assert g.p_cc.tolist() == [0.8, 1.0]
    with pytest.raises(ScheduleError, match="p_CC_r = 1.2 has no reference"):
        ReferenceGrid.from_solver(solve, [1.0, 1.2])


# --- schedule --------------------------------------------------------------------


def _run_schedule(sched: ReferenceSchedule, t_end: float, dt: float = 0.01):
    refs = [sched.reset(1.5)]
    for k in range(1, int(round((t_end - 1.5) / dt)) + 1):
        refs.append(sched.update(1.5 + k * dt))
    return refs


def test_schedule_limits_the_rate_and_reaches_the_demand():
    prof = ThrottleProfile(((2.0, 1.0), (2.0, 0.7), (3.0, 0.7), (3.0, 1.2)))
    sched = ReferenceSchedule(_toy_grid(), prof, rate_max_per_s=0.5)
    refs = _run_schedule(sched, 5.0)
    p = np.array([r.p_cc_r for r in refs])
    assert np.max(np.abs(np.diff(p))) <= 0.5 * 0.01 + 1e-12
    t = np.array([r.t_s for r in refs])
    # the update at t moves towards demand(t) over the tick before t: at 2.5 s it has
    # moved for 0.51 s at 0.5 /s from 1.0
    assert p[np.argmin(np.abs(t - 2.5))] == pytest.approx(0.745)
    assert p[np.argmin(np.abs(t - 2.9))] == pytest.approx(0.7)
    assert p[-1] == pytest.approx(1.2)
    assert refs[-1].demand == 1.2


def test_interpolating_schedule_relinearises_every_dp_and_at_rest():
    prof = ThrottleProfile(((2.0, 1.0), (2.0, 0.95)))
    sched = ReferenceSchedule(_toy_grid(), prof, rate_max_per_s=0.5, relinearise_dp=0.02)
    refs = _run_schedule(sched, 3.0)
    relin = [r for r in refs if r.relinearise]
    # start, after 0.02 and 0.04, and once at rest at 0.95
    assert [round(r.p_cc_r, 6) for r in relin] == [1.0, 0.98, 0.96, 0.95]
    x, _ = _toy_grid().interpolate(0.95)
    assert np.allclose(refs[-1].x_r, x)


def test_interpolating_schedule_follows_a_slow_ramp_without_relinearising_each_tick():
    prof = ThrottleProfile(((2.0, 1.0), (3.0, 0.9)))  # 0.1 /s, slower than the limit
    sched = ReferenceSchedule(_toy_grid(), prof, rate_max_per_s=0.5, relinearise_dp=0.01)
    refs = _run_schedule(sched, 3.5)
    assert sum(r.relinearise for r in refs) <= 12  # start + ~10 steps of 0.01 + at rest


def test_switching_schedule_uses_nodes_and_relinearises_on_change():
    prof = ThrottleProfile(((2.0, 1.0), (2.0, 0.7)))
    sched = ReferenceSchedule(_toy_grid(), prof, rate_max_per_s=1.0, mode="switch")
    refs = _run_schedule(sched, 3.0)
    assert {r.p_cc_r for r in refs} == {1.0, 0.8, 0.7}
    assert [r.p_cc_r for r in refs if r.relinearise] == [1.0, 0.8, 0.7]


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"rate_max_per_s": 0.0}, "rate_max_per_s must be positive"),
    ({"relinearise_dp": -1.0}, "relinearise_dp must be positive"),
    ({"mode": "spline"}, "unknown schedule mode"),
], ids=["rate", "dp", "mode"])
def test_schedule_errors(kwargs, match):
    with pytest.raises(ScheduleError, match=match):
        ReferenceSchedule(_toy_grid(), default_profile(), **kwargs)


def test_schedule_refuses_profile_outside_grid_and_time_going_back():
    with pytest.raises(ScheduleError, match="profile asks for p_CC_r in"):
        ReferenceSchedule(_toy_grid(), ThrottleProfile(((1.0, 1.3),)))
    sched = ReferenceSchedule(_toy_grid(), default_profile())
    sched.update(2.0)
    with pytest.raises(ScheduleError, match="time went back"):
        sched.update(1.9)


# --- the loop on the real plant ----------------------------------------------------


def test_constant_schedule_reproduces_run_closed_loop():
    """With a profile that never moves, the scheduled loop is run_closed_loop exactly."""
    from lpre_controller.bench.closed_loop import run_closed_loop
    from lpre_controller.registry import build_controller
    from lpre_plant.model.run_config import RunConfig

    grid = ReferenceGrid(np.array([1.0]), np.ones((1, 12)), np.ones((1, 5)))
    cfg = RunConfig(seed=-1, t_end_s=1.62)
    sched = ReferenceSchedule(grid, ThrottleProfile(((1.0, 1.0),)))
    a = run_scheduled(build_controller("mpc"), sched, cfg)
    b = run_closed_loop(build_controller("mpc"), np.ones(12), np.ones(5), cfg)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u_cmd, b.u_cmd)
    assert a.relinearised.sum() == 1  # only the start


def test_setpoint_limiter_moves_at_the_rate_and_is_due_every_dp():
    from lpre_controller.bench.schedule import SetpointLimiter, ThrottleProfile

    lim = SetpointLimiter(ThrottleProfile(((3.0, 1.0), (3.0, 0.7))), rate_max_per_s=0.5,
                          relinearise_dp=0.01)
    assert lim.update(3.0) == pytest.approx(0.7)  # first update: the demand itself
    lim = SetpointLimiter(ThrottleProfile(((0.0, 1.0), (3.0, 1.0), (3.0, 0.7))), 0.5, 0.01)
    lim.reset(2.99)
    assert lim.due()  # the first time
    due_at = []
    for k in range(1, 1000):
        t = 2.99 + 0.001 * k
        p = lim.update(t)
        if lim.due():
            due_at.append((t, p))
    # the step is limited to 0.5 /s and lands on 0.7 exactly; due every 0.01, then at rest
    ps = [p for _, p in due_at]
    assert ps[-1] == 0.7 and np.all(np.diff(ps) < 0)
    assert np.allclose(np.diff(ps)[:-1], -0.01, atol=6e-4)
    t_land = due_at[-1][0]
    assert t_land == pytest.approx(3.0 + 0.3 / 0.5, abs=2e-3)
    lim.update(5.0)
    assert not lim.due()  # at rest on a demand that does not move: nothing new


def test_throttle_node_profile_parameter_is_checked():
    from lpre_controller.throttle_node import profile_from_flat

    prof = profile_from_flat([3.0, 1.0, 4.0, 0.7])
    assert prof.points == ((3.0, 1.0), (4.0, 0.7))
    for bad in ([], [3.0], [3.0, 1.0, 4.0], [4.0, 1.0, 3.0, 0.7], [3.0, -1.0]):
        with pytest.raises(ScheduleError):
            profile_from_flat(bad)
