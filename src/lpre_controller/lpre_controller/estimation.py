"""State estimation for the controllers: a steady-state Kalman filter on the linear model.

With sensor noise on (`lpre_plant.model.sensors`), what reaches the
controller is a measurement y = x + v. The filter here runs on the same ZOH
model the controllers use (`linear.linearise` of f_s at the reference,
dt = 10 ms), in deviation variables, augmented with a constant additive
state disturbance d (the disturbance model of the offset-free correction,
`mpc.offset_free`: Muske & Badgwell 2002, Pannocchia & Rawlings 2003):

    dx_{k+1} = A_d dx_k + B_d du_k + d_k + w_x,    d_{k+1} = d_k + w_d,
    y_k - x_r = dx_k + v_k.

Without d a Kalman filter on a model that is not the plant is biased at
steady state (it trusts the model by the ratio of Q to R), and the bias
becomes a static error of the loop; with d (12 random-walk states, one per
channel: observable, since every state is measured) the one-step mismatch
goes into d_hat and the state estimate stays unbiased. The steady-state
gain comes from the discrete algebraic Riccati equation
(`scipy.linalg.solve_discrete_are`) of the augmented pair; each update
predicts with the command applied over the last period, then corrects:

    z^- = A_z z + B_z du,   z = z^- + L (y - x_r - C z^-),   L = P C'(C P C' + R)^-1.

Noise covariances. R = diag(sigma_v^2) from the sensor spec's sigmas
(fractions of nominal, the units of x), floored at `SIGMA_FLOOR`. Q is
the model mismatch, measured (see `MISMATCH_SIGMA`): the one-step
prediction error e_k = dx_{k+1} - A_d dx_k - B_d du_k of the linear model
along the noise-free nominal MPC run (in-process plant, 1.5-3 s) is a
constant part (-0.3 to -0.6 % per step on the pressures at 3 s: the d the
filter estimates) plus a varying part (the start transient, the servo lag
the model leaves out). The RMS of that varying part is the white process
noise w_x, and the random walk of d gets `DISTURBANCE_FRACTION` of it per
step.

`EstimatingController` puts the filter in front of any controller of
`protocol.Controller`: it feeds the estimate instead of the measurement,
re-linearises at every reference, and is switched by the setting
`estimator: none | kalman` (`EstimatorKind`, `with_estimator`).
"""

from __future__ import annotations

from collections.abc import Callable
from enum import StrEnum
from typing import Any

import numpy as np
import scipy.linalg

from lpre_controller.errors import ControllerError, SolverError
from lpre_controller.linear import check_reference, check_vector, linearise, zoh
from lpre_controller.protocol import ControllerStatus, split_reference
from lpre_controller.settings import N_U, N_X

__all__ = ["EstimatorKind", "parse_estimator", "SteadyStateKalman", "EstimatingController",
           "kalman_factory", "with_estimator", "MISMATCH_SIGMA", "DISTURBANCE_FRACTION",
           "SIGMA_FLOOR"]

#: White process noise per 10 ms step (fraction of nominal, STATE_NAMES order): the
#: RMS over 1.5-3 s of the one-step prediction error of the nominal linear model
#: minus its final value, along the noise-free nominal MPC run on the in-process
#: plant (measured for issue #15; speeds 0.006 / 0.023 %, pressures 0.5-1.3 %,
#: flows 0.6-1.8 %). Most of it is the start transient (1.5-1.7 s): from 1.7 s on it
#: is 0.2-0.55 of these values. A steady-state filter takes one Q for the whole
#: window; scaled by 0.3 or 0.1 it smooths more at the nominal point (MPC chatter
#: 0.0025 -> 0.0008 / 0.0004) but learns d too slowly at the other points (static
#: errors up to 0.9 % in MR_GG at p_CC_r = 0.7 with the MPC, 0.15-0.2 % in p_CC at 1.2),
#: so the measured values themselves are the default.
MISMATCH_SIGMA: tuple[float, ...] = (
    6e-5, 2.3e-4,  # omega_H, omega_O
    6.0e-3, 5.3e-3, 5.2e-3, 1.31e-2,  # p_CC, p_GG, p_LTH, p_VGC
    9.1e-3, 6.2e-3, 5.9e-3, 1.46e-2, 1.18e-2, 1.80e-2,  # mdot LTH, VCH, VCO, VGH, VGO, VGC
)
#: Random walk of each disturbance state per step, as a fraction of MISMATCH_SIGMA.
#: The constant part of the mismatch (up to 0.6 % per step) must be learnt within
#: the start transient, ~20 steps: a walk of 0.1 sigma per step covers 0.45 sigma in
#: 20 steps. Measured on the nominal MPC run with bench-class noise: 0.03 / 0.1 / 0.3
#: give chatter 0.0022 / 0.0025 / 0.0032 and p_CC errors (2.5-3 s RMS) 0.057 / 0.070 /
#: 0.074 %; 0.1 is kept as the middle, 0.03 is not tested off nominal.
DISTURBANCE_FRACTION = 0.1
#: Smallest measurement sigma used in R (fraction of nominal): keeps R invertible for
#: an ideal channel; at 1e-6 the filter follows that channel's measurement.
SIGMA_FLOOR = 1e-6


class EstimatorKind(StrEnum):
    """The setting `estimator`: what the controller is fed."""

    NONE = "none"  # the measurement itself
    KALMAN = "kalman"  # the steady-state Kalman estimate


def parse_estimator(value: Any) -> EstimatorKind:
    """The EstimatorKind named by value; ControllerError naming `estimator` otherwise."""
    if isinstance(value, EstimatorKind):
        return value
    if isinstance(value, str) and value in EstimatorKind._value2member_map_:
        return EstimatorKind(value)
    choices = " or ".join(repr(k.value) for k in EstimatorKind)
    raise ControllerError(f"estimator: expected {choices}, got {value!r}")


def _sigmas(name: str, value: Any) -> np.ndarray:
    v = check_vector(name, value, N_X)
    if np.any(v < 0.0):
        raise ControllerError(f"{name}: sigmas must be >= 0, got {v}")
    return v


class SteadyStateKalman:
    """Discrete steady-state Kalman filter on dx+ = A dx + B du (+ d), y = x + v.

    Build with `for_model`. The estimate is absolute (x_r added back);
    `update` is called once per control step.
    """

    def __init__(self, a_z: np.ndarray, b_z: np.ndarray, gain: np.ndarray, n_d: int,
                 x_r: np.ndarray, u_r: np.ndarray, d0: np.ndarray) -> None:
        self.a_z, self.b_z, self.gain = a_z, b_z, gain
        self.n_d = n_d
        self.x_r, self.u_r = x_r, u_r
        self.d0 = d0  # the disturbance estimate a reset starts from
        self._c = np.hstack([np.eye(N_X), np.zeros((N_X, n_d))])
        self._z: np.ndarray | None = None  # (dx_hat, d_hat); None: set by the next y
        self._d_start = d0.copy()  # d of the next initialisation from a measurement
        self._u_prev = u_r.copy()
        self.innovation = np.zeros(N_X)

    @classmethod
    def for_model(cls, a: Any, b: Any, meas_sigma: Any, process_sigma: Any | None = None,
                  *, disturbance: bool = True, disturbance_sigma: Any | None = None,
                  x_r: Any | None = None, u_r: Any | None = None, d0: Any | None = None
                  ) -> SteadyStateKalman:
        """The filter of the discrete model (A 12 x 12, B 12 x 5) at the reference (x_r, u_r).

        meas_sigma: the sensors' sigmas (12, fraction of nominal); process_sigma:
        white process noise per step (default `MISMATCH_SIGMA`); with disturbance
        (default) 12 random-walk disturbance states of sigma disturbance_sigma per
        step (default DISTURBANCE_FRACTION x process_sigma), starting at d0 (default 0).
        """
        a = np.asarray(a, dtype=float)
        b = np.asarray(b, dtype=float)
        if a.shape != (N_X, N_X) or b.shape != (N_X, N_U):
            raise ControllerError(f"A, B: expected ({N_X}, {N_X}) and ({N_X}, {N_U}), got "
                                  f"{a.shape} and {b.shape}")
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise ControllerError("A, B: elements must be finite")
        r_sig = np.maximum(_sigmas("meas_sigma", meas_sigma), SIGMA_FLOOR)
        q_sig = _sigmas("process_sigma", MISMATCH_SIGMA if process_sigma is None
                        else process_sigma)
        xr = np.ones(N_X) if x_r is None else x_r
        ur = np.ones(N_U) if u_r is None else u_r
        xr, ur = check_reference(xr, ur)
        n_d = N_X if disturbance else 0
        a_z = np.eye(N_X + n_d)
        a_z[:N_X, :N_X] = a
        b_z = np.zeros((N_X + n_d, N_U))
        b_z[:N_X] = b
        q_var = q_sig**2
        if disturbance:
            a_z[:N_X, N_X:] = np.eye(N_X)
            d_sig = (DISTURBANCE_FRACTION * q_sig if disturbance_sigma is None
                     else _sigmas("disturbance_sigma", disturbance_sigma))
            if np.any(d_sig <= 0.0):
                raise ControllerError(f"disturbance_sigma: must be > 0 (a disturbance "
                                      f"state without walk is never learnt), got {d_sig}")
            q_var = np.concatenate([q_var, d_sig**2])
        c = np.hstack([np.eye(N_X), np.zeros((N_X, n_d))])
        r = np.diag(r_sig**2)
        try:
            p = scipy.linalg.solve_discrete_are(a_z.T, c.T, np.diag(q_var), r)
        except (np.linalg.LinAlgError, ValueError) as err:
            raise SolverError(f"Kalman filter: discrete Riccati equation failed: {err}") from err
        gain = p @ c.T @ np.linalg.inv(c @ p @ c.T + r)
        d_init = np.zeros(n_d) if d0 is None or n_d == 0 else check_vector("d0", d0, N_X)
        est = cls(a_z, b_z, gain, n_d, xr, ur, d_init)
        rho = est.spectral_radius()
        if not rho < 1.0:
            raise SolverError(f"Kalman filter: error dynamics not stable (spectral radius "
                              f"{rho:.4f})")
        return est

    def error_dynamics(self) -> np.ndarray:
        """(I - L C) A_z: how the estimation error of the filtered estimate evolves."""
        n = self.a_z.shape[0]
        return (np.eye(n) - self.gain @ self._c) @ self.a_z

    def spectral_radius(self) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.error_dynamics()))))

    @property
    def x_hat(self) -> np.ndarray:
        """The current estimate of the absolute state (x_r before the first update)."""
        return self.x_r.copy() if self._z is None else self.x_r + self._z[:N_X]

    @property
    def d_hat(self) -> np.ndarray:
        """The disturbance estimate (zeros without disturbance states)."""
        if self.n_d == 0:
            return np.zeros(N_X)
        return self.d0.copy() if self._z is None else self._z[N_X:].copy()

    def reset(self, x0: Any | None = None, u_prev: Any | None = None,
              d0: Any | None = None) -> None:
        """Start again at the absolute state x0 (None: at the next measurement), with the
        command u_prev in force (default u_r) and the disturbance d0 (default the
        filter's d0)."""
        d = self.d0 if d0 is None or self.n_d == 0 else check_vector("d0", d0, N_X)
        self._u_prev = self.u_r.copy() if u_prev is None else check_vector("u_prev", u_prev,
                                                                            N_U)
        self._d_start = d.copy()
        if x0 is None:
            self._z = None
            return
        dx = check_vector("x0", x0, N_X) - self.x_r
        self._z = np.concatenate([dx, d[:self.n_d]])

    def update(self, y: Any, u_applied: Any | None = None, valid: Any | None = None
               ) -> np.ndarray:
        """The estimate after the measurement y (absolute, 12), the command u_applied (5)
        having been in force since the last update (default: the last one given).

        valid (12 booleans, default all): channels without a reading (a dropped
        sensor) get no correction, the prediction stands for them. The first
        update after a reset without x0 takes y itself as the estimate.
        """
        yv = check_vector("y", y, N_X)
        if u_applied is not None:
            self._u_prev = check_vector("u_applied", u_applied, N_U)
        if self._z is None:
            self._z = np.concatenate([yv - self.x_r, self._d_start[:self.n_d]])
            self.innovation = np.zeros(N_X)
            return self.x_hat
        z_pred = self.a_z @ self._z + self.b_z @ (self._u_prev - self.u_r)
        innov = (yv - self.x_r) - z_pred[:N_X]
        if valid is not None:
            mask = np.asarray(valid, dtype=bool).ravel()
            if mask.shape != (N_X,):
                raise ControllerError(f"valid: expected {N_X} booleans, got {mask.size}")
            innov = np.where(mask, innov, 0.0)
        self.innovation = innov
        self._z = z_pred + self.gain @ innov
        return self.x_hat

    def carry_from(self, old: SteadyStateKalman, u_prev: Any | None = None) -> None:
        """Take over the estimate of `old` (a filter at another reference): the absolute
        state estimate, and the learnt part of d (d - d0) added to this filter's d0;
        u_prev is the command in force (default: old's)."""
        u = old._u_prev if u_prev is None else u_prev
        d = self.d0 + (old.d_hat - old.d0) if self.n_d else None
        self.reset(None if old._z is None else old.x_hat, u, d)


EstimatorFactory = Callable[[np.ndarray, np.ndarray], SteadyStateKalman]


def kalman_factory(model: Any, dt_s: float, meas_sigma: Any, process_sigma: Any | None = None,
                   *, disturbance: bool = True) -> EstimatorFactory:
    """(x_r, u_r) -> the filter on `linear.linearise(model, x_r, u_r, dt_s)`, as the
    controllers linearise; d starts at the f_s residual held over one period (the
    affine term the linear model drops, `mpc.offset_free` uses the same prior)."""
    r_sig = _sigmas("meas_sigma", meas_sigma)
    q_sig = None if process_sigma is None else _sigmas("process_sigma", process_sigma)

    def build(x_r: np.ndarray, u_r: np.ndarray) -> SteadyStateKalman:
        lin = linearise(model, x_r, u_r, dt_s)
        d0 = zoh(lin.a_c, lin.f_r[:, None], lin.dt_s)[1].ravel()
        return SteadyStateKalman.for_model(lin.a_d, lin.b_d, r_sig, q_sig,
                                           disturbance=disturbance, x_r=lin.x_r,
                                           u_r=lin.u_r, d0=d0)

    return build


class EstimatingController:
    """A controller fed with a state estimate instead of the measurement.

    Satisfies `protocol.Controller`; every other attribute (u_prev, inputs,
    last_target, ...) is the wrapped controller's. With no factory it passes the
    measurement through unchanged.
    """

    def __init__(self, controller: Any, estimator_factory: EstimatorFactory | None) -> None:
        self.inner = controller
        self.factory = estimator_factory
        self.estimator: SteadyStateKalman | None = None
        self._u_last: np.ndarray | None = None
        self.last_measurement: np.ndarray | None = None
        self.last_estimate: np.ndarray | None = None

    def __getattr__(self, name: str) -> Any:
        if name == "inner":  # not set yet (copy, pickle): no recursion
            raise AttributeError(name)
        return getattr(self.inner, name)

    def _inner_u_prev(self, fallback: np.ndarray) -> np.ndarray:
        u = getattr(self.inner, "u_prev", None)
        return fallback if u is None else np.asarray(u, dtype=float).copy()

    def reset(self, x_r: Any, u_r: Any, u_prev: Any | None = None) -> None:
        """Reset the controller, and a fresh filter linearised at (x_r, u_r)."""
        self.inner.reset(x_r, u_r, u_prev)
        xr, ur = check_reference(x_r, u_r)
        self._u_last = self._inner_u_prev(ur if u_prev is None else
                                          check_vector("u_prev", u_prev, N_U))
        self.estimator = None if self.factory is None else self.factory(xr, ur)
        if self.estimator is not None:
            self.estimator.reset(None, self._u_last)

    def set_reference(self, reference: Any, u_prev: Any | None = None) -> None:
        """New reference for the controller; the filter is re-linearised there and
        carries its estimate over (`SteadyStateKalman.carry_from`)."""
        x_r, u_r = split_reference(reference)
        self.inner.set_reference(reference, u_prev)
        fallback = self._u_last if u_prev is None else check_vector("u_prev", u_prev, N_U)
        self._u_last = self._inner_u_prev(u_r if fallback is None else fallback)
        old = self.estimator
        if self.factory is not None:
            self.estimator = self.factory(x_r, u_r)
            if old is None:
                self.estimator.reset(None, self._u_last)
            else:
                self.estimator.carry_from(old, self._u_last)

    def hand_over(self, x: Any, u_prev: Any) -> None:
        """Bumpless transfer (protocol.py): the filter restarts at the measurement x with
        u_prev in force, and the controller takes over at x."""
        xv = check_vector("x", x, N_X)
        self._u_last = check_vector("u_prev", u_prev, N_U)
        if self.estimator is not None:
            self.estimator.reset(None, self._u_last)
        self.inner.hand_over(xv, u_prev)

    def step(self, x: Any, t: float) -> tuple[np.ndarray, ControllerStatus]:
        """Estimate from the measurement x, then one step of the controller on the estimate."""
        y = check_vector("x", x, N_X)
        self.last_measurement = y
        x_in = y if self.estimator is None else self.estimator.update(y, self._u_last)
        self.last_estimate = x_in
        u, status = self.inner.step(x_in, t)
        self._u_last = np.asarray(u, dtype=float).copy()
        return u, status


def with_estimator(controller: Any, estimator: str | EstimatorKind, meas_sigma: Any,
                   process_sigma: Any | None = None) -> Any:
    """The controller as the setting `estimator` asks: itself (none) or wrapped in
    an EstimatingController with the Kalman filter on its own model and period."""
    kind = parse_estimator(estimator)
    if kind == EstimatorKind.NONE:
        return controller
    factory = kalman_factory(controller.model, float(controller.settings.dt_s), meas_sigma,
                             process_sigma)
    wrapped = EstimatingController(controller, factory)
    x_r = getattr(controller, "x_r", None)
    problem = getattr(controller, "problem", None)
    if x_r is None and problem is not None:  # the MPC keeps its reference in its problem
        x_r, u_r = problem.lin.x_r, problem.lin.u_r
    else:
        u_r = getattr(controller, "u_r", None)
    if x_r is not None and u_r is not None:  # already reset: give the filter that reference
        wrapped.estimator = factory(np.asarray(x_r), np.asarray(u_r))
        wrapped._u_last = wrapped._inner_u_prev(np.asarray(u_r, dtype=float))
        wrapped.estimator.reset(None, wrapped._u_last)
    return wrapped
