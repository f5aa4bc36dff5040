"""The state estimator of issue #15 (lpre_controller.estimation): the steady-state Kalman
filter on the controllers' linear model is stable, exact without noise, better than the
raw measurement with noise and unbiased under a constant model mismatch thanks to its
disturbance states; the wrapper satisfies the controller protocol; and in closed loop
on the plant with bench-class sensor noise it cuts the command chatter of the MPC and
the LQR without losing the limits."""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from lpre_controller.errors import ControllerError
from lpre_controller.estimation import (
    MISMATCH_SIGMA,
    EstimatingController,
    SteadyStateKalman,
    kalman_factory,
    parse_estimator,
    with_estimator,
)
from lpre_controller.linear import linearise
from lpre_controller.protocol import Controller, ControllerStatus, StatusCode
from lpre_plant.model.nlss import build_fs
from lpre_plant.model.scaling import N_U, N_X, STATE_NAMES
from lpre_plant.model.sensors import SensorModel, SensorSpec

DT_S = 0.01
I_PCC = STATE_NAMES.index("p_CC")
BENCH = SensorSpec.bench_class(seed=1)


@cache
def _fs():
    return build_fs()


@cache
def _nominal_lin():
    return linearise(_fs(), np.ones(N_X), np.ones(N_U), DT_S)


def _filter(**kw) -> SteadyStateKalman:
    lin = _nominal_lin()
    return SteadyStateKalman.for_model(lin.a_d, lin.b_d, BENCH.sigma, **kw)


def _simulate(n, rng, d_true, process=True):
    """The linear model as the truth: dx+ = A dx + B du + d (+ white mismatch)."""
    lin = _nominal_lin()
    dx = rng.normal(0.0, 0.02, N_X)
    xs, us = [], []
    for k in range(n):
        du = 0.02 * np.sin(0.07 * k + np.arange(N_U))
        xs.append(1.0 + dx)
        us.append(1.0 + du)
        w = rng.normal(0.0, MISMATCH_SIGMA) if process else 0.0
        dx = lin.a_d @ dx + lin.b_d @ du + d_true + w
    return np.array(xs), np.array(us)


@pytest.mark.parametrize("disturbance", [True, False], ids=["with_d", "without_d"])
def test_the_kalman_error_dynamics_are_inside_the_unit_circle(disturbance):
    est = _filter(disturbance=disturbance)
    eig = np.abs(np.linalg.eigvals(est.error_dynamics()))
    assert eig.size == (24 if disturbance else 12)
    assert eig.max() < 1.0
    assert est.spectral_radius() == pytest.approx(eig.max())


def test_without_noise_the_estimate_converges_to_the_true_state_and_disturbance():
    rng = np.random.default_rng(0)
    d_true = rng.normal(0.0, 0.005, N_X)  # the size of the measured one-step mismatch
    xs, us = _simulate(400, rng, d_true, process=False)
    est = _filter()
    est.reset(np.ones(N_X), np.ones(N_U))  # a wrong start: the reference, d = 0
    errs = []
    for k in range(1, len(xs)):
        errs.append(np.max(np.abs(est.update(xs[k], us[k - 1]) - xs[k])))
    assert errs[0] > 1e-3  # it did start wrong
    assert errs[-1] < 1e-9
    np.testing.assert_allclose(est.d_hat, d_true, atol=1e-9)


def test_without_disturbance_states_a_constant_mismatch_biases_the_estimate():
    rng = np.random.default_rng(1)
    d_true = np.full(N_X, 0.004)
    xs, us = _simulate(400, rng, d_true, process=False)
    final = {}
    for disturbance in (True, False):
        est = _filter(disturbance=disturbance)
        est.reset(None, us[0])
        for k in range(1, len(xs)):
            x_hat = est.update(xs[k], us[k - 1])
        final[disturbance] = np.max(np.abs(x_hat - xs[-1]))
    assert final[True] < 1e-7
    assert final[False] > 1e-4  # the plain filter trusts the model and keeps an offset


def test_with_noise_the_estimate_is_closer_to_the_truth_than_the_measurement():
    rng = np.random.default_rng(2)
    d_true = rng.normal(0.0, 0.005, N_X)
    xs, us = _simulate(3000, rng, d_true)
    sensors = SensorModel(BENCH, run_seed=2)
    est = _filter()
    est.reset(None, us[0])
    ys, hats = [], []
    for k in range(len(xs)):
        y = sensors.measure(k, 1.5 + k * DT_S, xs[k])
        ys.append(y)
        hats.append(est.update(y, us[k - 1] if k else us[0]))
    tail = slice(500, None)  # after the filter has settled
    err_meas = np.sqrt(np.mean((np.array(ys) - xs)[tail] ** 2, axis=0))
    err_hat = np.sqrt(np.mean((np.array(hats) - xs)[tail] ** 2, axis=0))
    assert err_meas == pytest.approx(BENCH.sigma, rel=0.1)  # the sensors' own spread
    assert np.all(err_hat < err_meas)
    assert err_hat[I_PCC] < 0.9 * err_meas[I_PCC]  # 0.86: process noise > sensor noise
    assert np.mean(err_hat[6:] / err_meas[6:]) < 0.7  # the derived flows gain most (0.56)


def test_a_dropped_channel_is_predicted_from_the_model_and_the_others():
    rng = np.random.default_rng(3)
    d_true = rng.normal(0.0, 0.005, N_X)
    xs, us = _simulate(600, rng, d_true, process=False)
    est = _filter()
    est.reset(None, us[0])
    valid = np.ones(N_X, dtype=bool)
    held, hat = [], []
    for k in range(1, len(xs)):
        valid[I_PCC] = k < 300  # p_CC is lost from step 300: its reading holds step 299's
        y = xs[k].copy()
        if not valid[I_PCC]:
            y[I_PCC] = xs[299, I_PCC]
            held.append(abs(y[I_PCC] - xs[k, I_PCC]))
        x_hat = est.update(y, us[k - 1], valid=valid)
        if not valid[I_PCC]:
            hat.append(abs(x_hat[I_PCC] - xs[k, I_PCC]))
    assert max(held) > 1e-3  # the held reading goes wrong
    assert max(hat) < 1e-6  # the estimate does not (d was learnt before the drop)


def test_bad_inputs_are_refused_naming_them():
    lin = _nominal_lin()
    with pytest.raises(ControllerError, match=r"^meas_sigma: sigmas must be >= 0"):
        SteadyStateKalman.for_model(lin.a_d, lin.b_d, -np.ones(N_X))
    with pytest.raises(ControllerError, match=r"^A, B: expected \(12, 12\) and \(12, 5\)"):
        SteadyStateKalman.for_model(lin.a_d[:5], lin.b_d, BENCH.sigma)
    with pytest.raises(ControllerError, match=r"^disturbance_sigma: must be > 0"):
        SteadyStateKalman.for_model(lin.a_d, lin.b_d, BENCH.sigma,
                                    disturbance_sigma=np.zeros(N_X))
    est = _filter()
    with pytest.raises(ControllerError, match=r"^y: expected 12 elements, got 3"):
        est.update(np.ones(3), np.ones(N_U))
    with pytest.raises(ControllerError, match=r"^estimator: expected 'none' or 'kalman', "
                                              r"got 'ekf'"):
        parse_estimator("ekf")


class _Recorder:
    """A stand-in controller: records what it is fed and the calls it gets."""

    def __init__(self):
        self.model = _fs()
        self.fed: list[np.ndarray] = []
        self.calls: list[str] = []
        self.u_prev = np.ones(N_U)
        self.extra = "passed through"

    def reset(self, x_r, u_r, u_prev=None):
        self.calls.append("reset")
        self.u_prev = np.asarray(u_r if u_prev is None else u_prev, dtype=float)

    def set_reference(self, reference, u_prev=None):
        self.calls.append("set_reference")

    def hand_over(self, x, u_prev):
        self.calls.append("hand_over")
        self.u_prev = np.asarray(u_prev, dtype=float)

    def step(self, x, t):
        self.fed.append(np.array(x))
        u = 1.0 + 0.001 * len(self.fed) * np.ones(N_U)
        self.u_prev = u
        return u, ControllerStatus(t, 0.0, StatusCode.OK, "ok", 0.0, 0.0, 0.0, 0, "rec")


def test_the_wrapper_satisfies_the_protocol_and_feeds_the_estimate():
    inner = _Recorder()
    wrapped = EstimatingController(inner, kalman_factory(inner.model, DT_S, BENCH.sigma))
    assert isinstance(wrapped, Controller)
    wrapped.reset(np.ones(N_X), np.ones(N_U))
    sensors = SensorModel(BENCH, run_seed=0)
    for k in range(20):
        y = sensors.measure(k, 1.5 + k * DT_S, np.ones(N_X))
        wrapped.step(y, 1.5 + k * DT_S)
        np.testing.assert_array_equal(inner.fed[-1], wrapped.last_estimate)
        if k:
            assert not np.array_equal(inner.fed[-1], y)  # the estimate, not the reading
    assert wrapped.extra == "passed through"  # any other attribute is the inner's
    wrapped.hand_over(np.ones(N_X), np.full(N_U, 1.01))
    assert inner.calls == ["reset", "hand_over"]
    np.testing.assert_array_equal(wrapped.u_prev, np.full(N_U, 1.01))


def test_a_new_reference_relinearises_the_filter_and_keeps_the_estimate():
    inner = _Recorder()
    wrapped = EstimatingController(inner, kalman_factory(inner.model, DT_S, BENCH.sigma))
    wrapped.reset(np.ones(N_X), np.ones(N_U))
    for k in range(5):
        wrapped.step(np.full(N_X, 1.01), 1.5 + k * DT_S)
    before = wrapped.estimator
    x_hat = before.x_hat
    x_r2 = np.full(N_X, 1.02)
    wrapped.set_reference(np.concatenate([x_r2, np.full(N_U, 1.05)]))
    after = wrapped.estimator
    assert after is not before and inner.calls[-1] == "set_reference"
    np.testing.assert_array_equal(after.x_r, x_r2)
    assert not np.allclose(after.gain, before.gain)  # a new linearisation
    np.testing.assert_allclose(after.x_hat, x_hat, atol=1e-15)  # the estimate carried over


def test_estimator_none_is_the_controller_itself():
    inner = _Recorder()
    assert with_estimator(inner, "none", BENCH.sigma) is inner
    plain = EstimatingController(inner, None)
    plain.reset(np.ones(N_X), np.ones(N_U))
    y = np.linspace(0.9, 1.1, N_X)
    plain.step(y, 1.5)
    assert inner.fed[-1].tobytes() == y.tobytes()


# -- what the estimator buys in closed loop on the plant -------------------------------

class _NoisySensors:
    """A test adapter: the controller under test sees the state through a SensorModel
    (stepped at the control ticks: the 10 ms grid is enough for this comparison)."""

    def __init__(self, inner, spec):
        self.inner = inner
        self.sensors = SensorModel(spec, run_seed=-1)
        self._k = 0

    def reset(self, x_r, u_r, u_prev=None):
        self.inner.reset(x_r, u_r, u_prev)
        self.sensors.reset()
        self._k = 0

    def set_reference(self, reference, u_prev=None):
        self.inner.set_reference(reference, u_prev)

    def hand_over(self, x, u_prev):
        self.inner.hand_over(x, u_prev)

    def step(self, x, t):
        y = self.sensors.measure(self._k, t, x)
        self._k += 1
        return self.inner.step(y, t)


def _closed_loop(kind, estimator):
    from lpre_controller.bench.closed_loop import run_closed_loop
    from lpre_controller.bench.tuning import point_references
    from lpre_controller.registry import build_controller
    from lpre_plant.model.limits import evaluate_limits
    from lpre_plant.model.run_config import RunConfig

    refs, scaling = point_references()
    ref = refs["nominal"]
    ctrl = with_estimator(build_controller(kind), estimator, BENCH.sigma)
    run = run_closed_loop(_NoisySensors(ctrl, BENCH), ref.x_r, ref.u_r,
                          RunConfig(start_sections=tuple(ref.u_r)))
    late = run.t_ctrl[1:] >= 2.0
    chatter = float(np.sqrt(np.mean(np.diff(run.u_cmd, axis=0)[late] ** 2)))
    e = run.x[:, I_PCC] - ref.x_r[I_PCC]  # the true state, not the measurement
    p_cc_rms = float(np.sqrt(np.mean(e[run.t >= 2.5] ** 2)))
    report = evaluate_limits(run.x[:-1], run.u, scaling)
    margin = float(report.margin[run.t[:-1] >= 1.9].min())
    return chatter, p_cc_rms, margin


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["mpc", "lqr"])
def test_in_closed_loop_the_estimator_cuts_the_chatter_and_keeps_the_limits(kind):
    raw = _closed_loop(kind, "none")
    est = _closed_loop(kind, "kalman")
    # measured (nominal point, bench-class noise, seed 1): MPC 0.0109 -> 0.0025,
    # LQR 0.0069 -> 0.0013 RMS of du from 2 s; p_CC RMS error from 2.5 s 0.070 -> 0.070 %
    # and 0.139 -> 0.099 %
    assert est[0] < 0.4 * raw[0]
    assert est[1] <= 1.05 * raw[1]
    assert raw[2] > 0.0 and est[2] > 0.0  # every limit held from 1.9 s, both ways
