"""Closed loops on the ZOH linear model: limits met, offset-free tracking, statuses.

Seed paper Sec. 3.2 (first-move and sectional-velocity limits, integral
action) and Sec. 4.1 (the baselines share the interface and the limits).
"""

from __future__ import annotations

import numpy as np
import pytest

from lpre_controller.baselines.lqr import build_lqr
from lpre_controller.baselines.open_loop import build_open_loop
from lpre_controller.baselines.pid import build_pid
from lpre_controller.linear import linearise, setpoint_rows
from lpre_controller.mpc.robust_mpc import build_mpc
from lpre_controller.mpc.solution import objective, terminal_values
from lpre_controller.protocol import Controller, StatusCode
from lpre_controller.settings import MPCSettings
from lpre_plant.model.limits import nominal_limits
from lpre_plant.model.nlss import build_fs

DT = 0.01
BUILDERS = {"mpc": build_mpc, "pid": build_pid, "lqr": build_lqr, "ol": build_open_loop}


def _mpc_setpoints(model):
    return build_mpc(model, MPCSettings(integral_states="setpoints"))


@pytest.fixture(scope="module")
def fs():
    return build_fs()


@pytest.fixture(scope="module")
def lin(fs):
    return linearise(fs, np.ones(12), np.ones(5), DT)


def _run(ctrl, lin, x0, n, d_x=None, d_u=None):
    """Simulate x+ = 1 + A_d (x - 1) + B_d (u - 1 + d_u) + d_x; returns x (n+1), u (n), statuses."""
    d_x = np.zeros(12) if d_x is None else d_x
    d_u = np.zeros(5) if d_u is None else d_u
    xs, us, sts = [x0], [], []
    x = x0
    for k in range(n):
        u, st = ctrl.step(x, 1.5 + DT * k)
        x = 1.0 + lin.a_d @ (x - 1.0) + lin.b_d @ (u - 1.0 + d_u) + d_x
        xs.append(x)
        us.append(u)
        sts.append(st)
    return np.array(xs), np.array(us), sts


@pytest.mark.parametrize("kind", list(BUILDERS))
def test_every_command_meets_section_bounds_and_rate_limits(fs, lin, kind):
    """From a far start (flows at 40 %) and an off-centre previous command, every
    command stays in [u_min, u_max] and moves at most rate_max * dt per period."""
    lim = nominal_limits()
    ctrl = BUILDERS[kind](fs)
    assert isinstance(ctrl, Controller)
    u_prev = np.array([0.4, 1.8, 0.5, 1.6, 0.9])
    ctrl.reset(np.ones(12), np.ones(5), u_prev)
    x0 = np.ones(12)
    x0[6:] = 0.4
    x0[:2] = 0.7
    _, us, sts = _run(ctrl, lin, x0, 60)
    steps = np.diff(np.vstack([u_prev, us]), axis=0)
    assert np.all(np.abs(steps) <= lim.u_rate_max * DT * (1 + 1e-9) + 1e-12)
    assert np.all(us >= lim.u_min - 1e-12) and np.all(us <= lim.u_max + 1e-12)
    assert np.any(np.isclose(np.abs(steps), lim.u_rate_max * DT))  # the limit did bind
    for st in sts:
        assert st.status == StatusCode.OK
        assert np.isfinite([st.solve_time_ms, st.cost, st.max_violation, st.slack]).all()
        assert st.max_violation >= 0.0


DISTURBANCES = {
    "input-bias": (None, np.array([0.02, -0.02, 0.01, 0.0, 0.01])),
    "torque-bias": (0.001 * np.eye(12)[0], None),
}


@pytest.mark.parametrize("kind", ["mpc", "mpc-setpoints", "lqr", "pid"])
@pytest.mark.parametrize("dist", list(DISTURBANCES))
def test_integral_action_tracks_without_offset(fs, lin, kind, dist):
    """Constant disturbances: p_CC and the three mixture ratios converge to the reference."""
    d_x, d_u = DISTURBANCES[dist]
    ctrl = _mpc_setpoints(fs) if kind == "mpc-setpoints" else BUILDERS[kind](fs)
    xs, us, _ = _run(ctrl, lin, np.ones(12), 500, d_x=d_x, d_u=d_u)
    c_y = setpoint_rows(fs.scaling, np.ones(12))
    err = (xs - 1.0) @ c_y.T  # p_CC and relative MR errors
    tol = {"mpc": 1e-4, "mpc-setpoints": 1e-3, "lqr": 1e-4, "pid": 1e-3}[kind]
    assert np.max(np.abs(err[-50:])) < tol
    assert np.max(np.abs(err[-1] - err[-50])) < tol  # settled, not drifting through


def test_open_loop_keeps_the_offset_of_a_disturbance(fs, lin):
    """The counter-check: without feedback the same disturbance leaves an offset."""
    xs, _, _ = _run(build_open_loop(fs), lin, np.ones(12), 300, d_u=DISTURBANCES["input-bias"][1])
    c_y = setpoint_rows(fs.scaling, np.ones(12))
    assert np.max(np.abs((xs[-1] - 1.0) @ c_y.T)) > 1e-3


@pytest.mark.parametrize("mode", ["x_z", "setpoints"])
def test_mpc_integral_state_is_the_integrated_measured_error(fs, lin, mode):
    mpc = build_mpc(fs, MPCSettings(integral_states=mode))
    rng = np.random.default_rng(5)
    c_z = (np.eye(12)[[2, 7, 8, 9, 10]] if mode == "x_z"
           else setpoint_rows(fs.scaling, np.ones(12)))
    z = np.zeros(c_z.shape[0])
    k_i = np.asarray(mpc.settings.k_i_diag_1_s)
    for k in range(5):
        x = 1.0 + 0.01 * rng.standard_normal(12)
        mpc.step(x, DT * k)
        z = z + DT * k_i * (c_z @ (x - 1.0))
        np.testing.assert_allclose(mpc.integral_state, z, rtol=1e-12)


def test_condensed_scenario_costs_equal_direct_simulation(fs):
    """The exact reformulation: J_i = J_0(U) + g_i'U + c_i for arbitrary U, x_0, z_0."""
    mpc = build_mpc(fs)
    p = mpc.problem
    rng = np.random.default_rng(2)
    for _ in range(5):
        dx0 = 0.05 * rng.standard_normal(12)
        z0 = 0.05 * rng.standard_normal(5)
        u = 0.05 * rng.standard_normal(p.n_u_dec)
        xs, _, costs = p.simulate(dx0, z0, u)
        j0 = 0.5 * u @ p.hess @ u + p.nominal_gradient(dx0, z0) @ u + p.nominal_constant(dx0, z0)
        np.testing.assert_allclose(j0 + p.g @ u + p.scenario_constants(dx0, z0), costs,
                                   rtol=1e-10)
        x_nom = (p.phi @ dx0 + p.gamma @ u).reshape(-1, 12)
        np.testing.assert_allclose(xs, x_nom[None] + p.offsets.reshape(len(costs), -1, 12),
                                   atol=1e-12)
        zero = np.zeros(p.n_slack)
        assert objective(p, dx0, z0, u, zero, np.zeros(1)) == pytest.approx(costs.max(),
                                                                             rel=1e-10)


def test_fast_path_meets_the_terminal_ellipsoid_and_reports_its_path(fs):
    """Far from the reference the ellipsoid binds; the solution satisfies it to tolerance."""
    mpc = build_mpc(fs)
    p = mpc.problem
    rng = np.random.default_rng(4)
    paths = set()
    for scale in (0.005, 0.01, 0.02, 0.1):
        x = 1.0 + scale * rng.uniform(-1, 1, 12)
        sol = mpc.solve(x, "daqp")
        assert sol.success, sol.status_text
        paths.add(sol.path.split("(")[0])
        q = terminal_values(p, x - 1.0, sol.u)
        assert np.all(q <= p.terminal.alpha_p * (1 + 1e-6) + sol.term_slack[p.slack_of_term])
    assert paths & {"daqp+mu", "daqp+slack"}, paths
