"""LQR baseline with integral action on the MPC's linearisation (seed paper Sec. 4.1).

The ZOH model of f_s at the reference is augmented with integral states of
the four tracked quantities, z_{k+1} = z_k + dt K_I C_y dx_k, with C_y the
rows of p_CC, MR_CC, MR_GG and MR_PI linear in the flows (`setpoint_rows`);
the discrete Riccati equation of (A_aug, B_aug, dt blkdiag(Q, S), dt R) gives
du = K_aug (dx, z). The MPC's x_z (p_CC and four flows) is not used here: at
every equilibrium p_CC is proportional to mdot_VCH + mdot_VCO (choked
throat), so five integrators of x_z have one direction no input can move at
steady state, an eigenvalue 1 of the augmented pair that is not stabilisable
and for which the Riccati equation has no solution. The command
is clipped to the section bounds and rate limits; the integrators hold while
any channel is clipped (conditional integration, anti-windup). It knows
nothing of the state constraints.

With `offset_free` the MPC's correction is reused as it is
(`mpc.offset_free.OffsetFreeEstimator`, same settings, same gate): the
filtered disturbance estimate gives the steady-state target (dx_s, du_s),
the LQR regulates dx - dx_s and adds du_s to its command, and the
integrators integrate C_y (dx - dx_s), the error against the target, as the
MPC's do.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg

from lpre_controller.baselines.base import BaselineBase
from lpre_controller.errors import SolverError
from lpre_controller.linear import LinearModel, linearise, setpoint_rows
from lpre_controller.mpc.offset_free import OffsetFreeEstimator, TargetShift
from lpre_controller.settings import N_U, N_X, LQRSettings

_N_I = 4  # integral states: p_CC, MR_CC, MR_GG, MR_PI

__all__ = ["LQRController", "build_lqr", "lqr_integral_gain"]


def lqr_integral_gain(lin: LinearModel, c_y: np.ndarray, settings: LQRSettings
                      ) -> np.ndarray:
    """K_aug (5 x 16) of the discrete LQR on (dx, z); du = K_aug @ (dx, z)."""
    dt = settings.dt_s
    a = np.zeros((N_X + _N_I, N_X + _N_I))
    a[:N_X, :N_X] = lin.a_d
    a[N_X:, :N_X] = dt * np.diag(settings.k_i_diag_1_s) @ c_y
    a[N_X:, N_X:] = np.eye(_N_I)
    b = np.zeros((N_X + _N_I, N_U))
    b[:N_X] = lin.b_d
    q = dt * np.diag(np.concatenate([settings.q_diag, settings.s_diag]))
    r = dt * np.diag(settings.r_diag)
    try:
        x = scipy.linalg.solve_discrete_are(a, b, q, r)
    except (np.linalg.LinAlgError, ValueError) as err:
        raise SolverError(f"discrete Riccati equation of the LQR failed: {err}") from err
    k = -np.linalg.solve(r + b.T @ x @ b, b.T @ x @ a)
    rho = float(np.max(np.abs(np.linalg.eigvals(a + b @ k))))
    if not rho < 1.0:
        raise SolverError(f"LQR closed loop not stable (spectral radius {rho:.4f})")
    return k


class LQRController(BaselineBase):
    """Discrete LQR with integral action, rescheduled at every reference."""

    settings_type = LQRSettings
    name = "lqr"
    bias_on_hand_over = True

    def __init__(self, model: Any, settings: LQRSettings | None = None,
                 limits: Any | None = None) -> None:
        super().__init__(model, settings, limits)
        self._z = np.zeros(_N_I)
        self.gain = np.zeros((N_U, N_X + _N_I))
        self._c_y = np.zeros((_N_I, N_X))
        self._dx = np.zeros(N_X)
        self._estimator: OffsetFreeEstimator | None = None
        self.last_target: TargetShift | None = None

    def _on_reset(self) -> None:
        st = self.settings
        self.lin = linearise(self.model, self.x_r, self.u_r, st.dt_s)
        self._c_y = setpoint_rows(self.model.scaling, self.x_r)
        self.gain = lqr_integral_gain(self.lin, self._c_y, st)
        self._z = np.zeros(_N_I)
        self._estimator = None
        if st.offset_free:
            self._estimator = OffsetFreeEstimator(
                self.lin, self._c_y, st.offset_free_gain, st.offset_free_max_shift,
                st.offset_free_gate, self.inputs.u_min, self.inputs.u_max,
                max(1, round(st.offset_free_gate_s / st.dt_s)))

    @property
    def integral_state(self) -> np.ndarray:
        return self._z.copy()

    def _on_hand_over(self, x: np.ndarray) -> np.ndarray:
        """Bumpless transfer: the first command's gap to u_prev, closed by the decaying
        bias of `BaselineBase.hand_over`; the integral states stay at zero.

        The first step commands u_r + du_s + K_x (dx - dx_s) + K_z z, (dx_s, du_s)
        the offset-free target of that step (`OffsetFreeEstimator.preview`, zero
        while its gate is closed). Setting z instead (least squares: K_z is 5 x
        4, the rate-weighted residual is up to 0.55 of a rate step at 1.5 s)
        plants a bias in states that barely move: with k_i = 0.05 1/s the
        integrator modes of the closed loop have time constants of 127 s to
        4000 s, and p_CC was still 3.0 % (1.5 s start) and 3.2 % (1.2 s) off its
        reference at 3 s, against 0.001 % and 0.000 % without. The offset-free
        estimate is not touched either: it is a model-mismatch estimate, gated
        until the errors are small, not a memory of the command.
        """
        shift = TargetShift.zero() if self._estimator is None else \
            self._estimator.preview(x)
        u_first = self.u_r + shift.du_s + self.gain @ np.concatenate(
            [x - self.x_r - shift.dx_s, self._z])
        return u_first - self._u_prev

    def _command(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        if self._estimator is None:
            self._dx = dx
            return self.u_r + self.gain @ np.concatenate([dx, self._z])
        shift = self._estimator.update(x)
        self.last_target = shift
        self._dx = dx - shift.dx_s
        return self.u_r + shift.du_s + self.gain @ np.concatenate([self._dx, self._z])

    def _after_limit(self, x: np.ndarray, u: np.ndarray) -> None:
        if self._estimator is not None:
            self._estimator.record_command(u)
        if not np.any(self._clipped):
            self._z = self._z + self.settings.dt_s * np.asarray(self.settings.k_i_diag_1_s) \
                * (self._c_y @ self._dx)


def build_lqr(model: Any, settings: LQRSettings | None = None, limits: Any | None = None,
              x_r: Any | None = None, u_r: Any | None = None) -> LQRController:
    """An LQR controller, reset at (x_r, u_r) (default: the nominal point)."""
    ctrl = LQRController(model, settings, limits)
    ctrl.reset(np.ones(N_X) if x_r is None else x_r, np.ones(N_U) if u_r is None else u_r)
    return ctrl
