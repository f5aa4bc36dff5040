"""Offset-free correction of the MPC (offset_free.py): target, change of variables, loop.

* a zero target shift gives the solver paths' unshifted solutions bit for bit;
* the steady-state target satisfies its equations (and stays in its box);
* on the MPC's own linear model with a constant input disturbance added, the
  offset-free MPC drives the tracked quantities to their references and the
  plain MPC (same weights, no integral action) keeps an offset;
* until the tracked errors have stayed in the gate it is the plain MPC;
* the estimate restarts at `reset` and keeps what it learnt at `set_reference`;
* bad settings are refused with messages naming the field.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lpre_controller.errors import ControllerError
from lpre_controller.linear import setpoint_rows
from lpre_controller.mpc.offset_free import OffsetFreeEstimator, TargetShift
from lpre_controller.mpc.robust_mpc import MPCController
from lpre_controller.settings import MPCSettings
from lpre_plant.model.nlss import build_fs

# A reference off the nominal point (f_s residual non-zero there), x and u
# perturbed like the equivalence tests' fallback references.
_X_OFF = 1.0 + 0.03 * np.sin(np.arange(12) + 1.0)
_U_OFF = 1.0 + 0.05 * np.cos(np.arange(5) + 1.0)


@pytest.fixture(scope="module")
def model():
    return build_fs()


def _mpc(model, **kw) -> MPCController:
    mpc = MPCController(model, MPCSettings(**kw))
    mpc.reset(np.ones(12), np.ones(5))
    return mpc


def _estimator(mpc: MPCController, max_shift: float = 1.0) -> OffsetFreeEstimator:
    lin = mpc.problem.lin
    return OffsetFreeEstimator(lin, setpoint_rows(mpc.model.scaling, lin.x_r), 0.05,
                               max_shift, 0.04, mpc.inputs.u_min, mpc.inputs.u_max)


@pytest.mark.parametrize("path", ["daqp", "ipopt"])
@pytest.mark.slow
def test_zero_shift_is_bit_for_bit_the_unshifted_problem(model, path):
    # two controllers with the same history: DAQP warm-starts from the last solve
    mpc_a, mpc_b = _mpc(model), _mpc(model)
    rng = np.random.default_rng(3)
    for scale in (0.002, 0.05, 0.15):
        x = np.ones(12) * (1.0 + scale * rng.uniform(-1, 1, 12))
        z0 = 0.02 * rng.standard_normal(5)
        u_prev = 1.0 + 0.01 * rng.uniform(-1, 1, 5)
        plain = mpc_a.solve(x, path=path, z0=z0, u_prev=u_prev)
        zero = mpc_b.solve(x, path=path, z0=z0, u_prev=u_prev, shift=TargetShift.zero())
        assert plain.success and zero.success
        np.testing.assert_array_equal(plain.u, zero.u)
        np.testing.assert_array_equal(plain.slack, zero.slack)
        assert plain.cost == zero.cost


def test_a_shift_moves_bounds_and_rows_and_both_paths_agree(model):
    mpc = _mpc(model)
    p = mpc.problem
    shift = TargetShift(0.01 * np.linspace(-1, 1, 12), 0.02 * np.array([1, -1, 0.5, 0, 1]))
    lo, hi = p.first_move_bounds(np.ones(5), shift)
    lo0, hi0 = p.first_move_bounds(np.ones(5))
    np.testing.assert_allclose(lo, lo0 - shift.du_s, rtol=0, atol=1e-15)
    np.testing.assert_allclose(hi, hi0 - shift.du_s, rtol=0, atol=1e-15)
    np.testing.assert_allclose(p.state_rhs(np.zeros(12), shift) - p.state_rhs(np.zeros(12)),
                               -np.tile(p.rows.c @ shift.dx_s, p.n_steps), atol=1e-14)
    x = np.ones(12) * (1.0 + 0.01 * np.cos(np.arange(12)))
    fast = mpc.solve(x, path="daqp", shift=shift)
    ref = mpc.solve(x, path="ipopt", shift=shift)
    assert fast.success and ref.success
    # the two paths solve the same shifted problem (IPOPT to ~sqrt(ipopt_tol))
    np.testing.assert_allclose(fast.first_move, ref.first_move, atol=1e-5)


def test_target_satisfies_its_equations(model):
    mpc = _mpc(model, offset_free=True)
    mpc.reset(_X_OFF, _U_OFF)
    est = _estimator(mpc)
    lin = mpc.problem.lin
    c_y = setpoint_rows(model.scaling, lin.x_r)
    rng = np.random.default_rng(7)
    for _ in range(5):
        d = 1e-3 * rng.standard_normal(12)
        t = est.target(d)
        assert not t.limited
        np.testing.assert_allclose((np.eye(12) - lin.a_d) @ t.dx_s - lin.b_d @ t.du_s, d,
                                   atol=1e-12)
        np.testing.assert_allclose(c_y @ t.dx_s, 0.0, atol=1e-12)
        # minimum norm: no component along the null space of C_y G
        g = np.linalg.solve(np.eye(12) - lin.a_d, lin.b_d)
        null = np.linalg.svd(c_y @ g)[2][-1]
        assert abs(null @ t.du_s) <= 1e-10 * max(1.0, np.linalg.norm(t.du_s))


def test_target_is_kept_in_its_box(model):
    mpc = _mpc(model, offset_free=True)
    est = _estimator(mpc, max_shift=0.05)
    lin = mpc.problem.lin
    d = 0.05 * lin.b_d @ np.ones(5) + 0.01 * np.ones(12)  # asks for more than 0.05
    t = est.target(d)
    assert t.limited
    assert np.all(np.abs(t.du_s) <= 0.05 + 1e-12)
    assert np.all(lin.u_r + t.du_s <= mpc.inputs.u_max + 1e-12)
    # the steady-state equation still holds; only C_y dx_s = 0 is given up
    np.testing.assert_allclose((np.eye(12) - lin.a_d) @ t.dx_s - lin.b_d @ t.du_s, d,
                               atol=1e-12)


def _run_linear_plant(mpc: MPCController, w_u: np.ndarray, n: int = 300) -> np.ndarray:
    """Closed loop on the MPC's own ZOH model plus the f_s residual and a constant
    input disturbance w_u (the valves pass u + w_u); returns the tracked errors C_y dx."""
    lin = mpc.problem.lin
    d_res = mpc._estimator.d_residual if mpc._estimator is not None else \
        _estimator(mpc).d_residual
    x = lin.x_r.copy()
    for k in range(n):
        u, status = mpc.step(x, 0.01 * k)
        assert status.status.name in ("OK", "INACCURATE")
        x = lin.x_r + lin.a_d @ (x - lin.x_r) + lin.b_d @ (u - lin.u_r + w_u) + d_res
    return setpoint_rows(mpc.model.scaling, lin.x_r) @ (x - lin.x_r)


def test_offset_free_removes_a_constant_disturbance_the_plain_mpc_does_not(model):
    w_u = np.array([0.02, -0.01, 0.015, 0.0, -0.02])  # sections 1-2 % off
    no_ki = {"k_i_diag_1_s": (0.0,) * 5}
    plain = MPCController(model, MPCSettings(offset_free=False, **no_ki))
    free = MPCController(model, MPCSettings(offset_free=True, **no_ki))
    for c in (plain, free):
        c.reset(_X_OFF, _U_OFF)
    e_plain = _run_linear_plant(plain, w_u)
    e_free = _run_linear_plant(free, w_u)
    assert np.max(np.abs(e_plain)) > 1e-3  # an offset of at least 0.1 %
    assert np.max(np.abs(e_free)) < 1e-6


def test_offset_free_with_the_integral_action_also_converges(model):
    w_u = np.array([0.02, -0.01, 0.015, 0.0, -0.02])
    free = MPCController(model, MPCSettings(offset_free=True))
    free.reset(_X_OFF, _U_OFF)
    assert np.max(np.abs(_run_linear_plant(free, w_u, n=400))) < 1e-6


def test_until_the_gate_opens_it_is_the_plain_mpc_bit_for_bit(model):
    # errors within 10 % from the start: the correction starts after 0.1 s = 10 steps
    plain = MPCController(model, MPCSettings(offset_free=False))
    free = MPCController(model, MPCSettings(offset_free=True))
    for c in (plain, free):
        c.reset(_X_OFF, _U_OFF)
    lin = free.problem.lin
    x = lin.x_r * (1.0 + 0.01 * np.sin(np.arange(12)))
    for k in range(12):
        u_p, _ = plain.step(x, 0.01 * k)
        u_f, _ = free.step(x, 0.01 * k)
        if k < 9:
            assert not free._estimator.armed
            np.testing.assert_array_equal(u_p, u_f)
            np.testing.assert_array_equal(free.last_target.du_s, np.zeros(5))
        x = lin.x_r + lin.a_d @ (x - lin.x_r) + lin.b_d @ (u_f - lin.u_r)
    assert free._estimator.armed
    assert np.any(free.last_target.du_s != 0.0)


def test_reset_restarts_and_set_reference_keeps_the_learnt_part(model):
    mpc = MPCController(model, MPCSettings(offset_free=True))
    mpc.reset(_X_OFF, _U_OFF)
    prior = mpc.disturbance_estimate
    np.testing.assert_array_equal(prior, mpc._estimator.d_residual)
    _run_linear_plant(mpc, np.array([0.02, 0.0, 0.0, 0.0, 0.0]), n=50)
    learnt = mpc.disturbance_estimate - prior
    assert np.linalg.norm(learnt) > 0.0
    mpc.set_reference(np.concatenate([np.ones(12), np.ones(5)]))
    np.testing.assert_allclose(mpc.disturbance_estimate - mpc._estimator.d_residual, learnt,
                               rtol=0, atol=1e-15)
    assert not mpc._estimator.armed  # a new transient: learning waits for the gate
    mpc.reset(_X_OFF, _U_OFF)
    np.testing.assert_array_equal(mpc.disturbance_estimate, prior)
    plain = _mpc(model)
    np.testing.assert_array_equal(plain.disturbance_estimate, np.zeros(12))
    assert plain.last_target is None


@pytest.mark.parametrize(("field", "value", "words"), [
    ("offset_free", "yes", "offset_free: expected a bool"),
    ("offset_free", 1, "offset_free: expected a bool"),
    ("offset_free_gain", 0.0, "offset_free_gain"),
    ("offset_free_gain", 1.5, "offset_free_gain"),
    ("offset_free_gain", math.nan, "offset_free_gain"),
    ("offset_free_gain", True, "offset_free_gain: expected a number"),
    ("offset_free_max_shift", 0.0, "offset_free_max_shift"),
    ("offset_free_max_shift", -1.0, "offset_free_max_shift"),
    ("offset_free_gate", 0.0, "offset_free_gate"),
    ("offset_free_gate", "wide", "offset_free_gate: expected a number"),
    ("offset_free_gate_s", -0.01, "offset_free_gate_s"),
    ("offset_free_gate_s", math.inf, "offset_free_gate_s"),
])
def test_bad_offset_free_settings_are_refused(field, value, words):
    with pytest.raises(ControllerError, match=words):
        MPCSettings(**{field: value})
    with pytest.raises(ControllerError, match=words):
        MPCSettings.from_dict({field: value})


def test_good_offset_free_settings_are_taken():
    st = MPCSettings.from_dict({"offset_free": True, "offset_free_gain": 1,
                                "offset_free_max_shift": 0.3, "offset_free_gate": 0.1,
                                "offset_free_gate_s": 0.0})
    assert st.offset_free is True
    assert st.offset_free_gain == 1.0 and isinstance(st.offset_free_gain, float)
    assert (st.offset_free_max_shift, st.offset_free_gate) == (0.3, 0.1)
    assert MPCSettings().offset_free is False  # the plain MPC unless configured
