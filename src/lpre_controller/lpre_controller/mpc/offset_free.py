"""Offset-free correction of the MPC: disturbance estimate and steady-state target.

The prediction model dx_{k+1} = A_d dx_k + B_d du_k (linear.py) is not the
plant: the simulator's equilibria differ from those of f_s by 3-8 %
(docs/model.md) and f_s does not even vanish at the reference. Following the
disturbance-model approach of Muske & Badgwell (2002) and Pannocchia &
Rawlings (2003), the mismatch is lumped into a constant additive state
disturbance d,

    dx_{k+1} = A_d dx_k + B_d du_k + d,

estimated each step from the last one-step prediction error with the command
actually sent, and low-pass filtered:

    d_hat <- d_hat + beta (dx_k - A_d dx_{k-1} - B_d du_{k-1} - d_hat).

The target (dx_s, du_s) is the steady state of the disturbed model at which
the four tracked quantities y = C_y dx (p_CC, MR_CC, MR_GG, MR_PI written
linearly in the flows, `linear.setpoint_rows`, zero exactly when they are at
their references) vanish:

    (I - A_d) dx_s - B_d du_s = d_hat,   C_y dx_s = 0.

The square system with the paper's five x_z rows instead of C_y is singular
(at every equilibrium p_CC is proportional to mdot_VCH + mdot_VCO; its
condition number is ~1e16 at 0.7, 1 and 1.2, see docs/controllers.md), so
the four tracked rows are used; they leave one degree of freedom, fixed as
the preprocessor fixes its own (least change of the sections): du_s is the
minimum-norm solution. With G = (I - A_d)^{-1} B_d and h = (I - A_d)^{-1} d,
dx_s = G du_s + h and du_s = -pinv(C_y G) C_y h.

The target is kept in a box: each |du_s| at most `offset_free_max_shift`
and u_r + du_s within the section bounds. When the minimum-norm du_s leaves
the box, du_s is the box-constrained least-squares solution of C_y dx_s = 0
(a section at its bound leaves four to meet the four rows); dx_s follows
from du_s, so the steady-state equation always holds and only C_y dx_s = 0
is given up when no admissible target meets it.

Nothing is corrected until every tracked error has stayed within
`offset_free_gate` for `offset_free_gate_s` (`update`): far from the
reference the one-step error is not a constant mismatch. When the gate
opens, d starts from the known part of the mismatch, the f_s residual at
the reference held over one period (the affine term `linear.py` drops).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from lpre_controller.errors import ControllerError
from lpre_controller.linear import LinearModel, zoh
from lpre_controller.settings import N_U, N_X

__all__ = ["TargetShift", "OffsetFreeEstimator"]

# Tikhonov weight of |du_s|^2 in the box-constrained target. It only picks the
# free direction (C_y G is 4 x 5): 1e-8 is 3e-4 of the smallest squared singular
# value of C_y G at the three test points (0.006^2 at p_CC = 1.2, 0.019^2 at 1,
# 0.026^2 at 0.7), so it moves the least-squares solution by that fraction at
# most along the weakest direction.
_RHO = 1e-8


@dataclass(frozen=True)
class TargetShift:
    """The steady-state target in deviation variables: the QP regulates dx - dx_s, du - du_s."""

    dx_s: np.ndarray  # (12,)
    du_s: np.ndarray  # (5,)
    limited: bool = False  # the box cut the minimum-norm target (C_y dx_s may be != 0)

    @classmethod
    def zero(cls) -> TargetShift:
        return cls(np.zeros(N_X), np.zeros(N_U))


class OffsetFreeEstimator:
    """Filtered constant-disturbance estimate and the target it implies, at one reference."""

    def __init__(self, lin: LinearModel, c_y: np.ndarray, gain: float, max_shift: float,
                 gate: float, u_min: np.ndarray, u_max: np.ndarray,
                 gate_steps: int = 1) -> None:
        n = N_X
        i_a = np.eye(n) - lin.a_d
        cond = float(np.linalg.cond(i_a))
        if not np.isfinite(cond) or cond > 1e12:  # A_d with an eigenvalue ~1: no steady state
            raise ControllerError(f"offset-free target: I - A_d is singular (cond {cond:.3g})")
        self.lin = lin
        self.c_y = np.asarray(c_y, dtype=float)
        self.gain = float(gain)
        self.max_shift = float(max_shift)
        self.gate = float(gate)
        self.gate_steps = max(int(gate_steps), 1)
        self._inv = np.linalg.inv(i_a)  # (I - A_d)^{-1}
        self.g_ss = self._inv @ lin.b_d  # steady-state gain of du
        m = self.c_y @ self.g_ss  # (4, 5)
        self.sv = np.linalg.svd(m, compute_uv=False)
        # -pinv(C_y G) C_y (I - A)^{-1}: d -> minimum-norm du_s
        self._t_u = -np.linalg.pinv(m) @ self.c_y @ self._inv
        self._box_lo = np.maximum(np.asarray(u_min, dtype=float) - lin.u_r, -self.max_shift)
        self._box_hi = np.minimum(np.asarray(u_max, dtype=float) - lin.u_r, self.max_shift)
        self._lsq_a = np.vstack([m, np.sqrt(_RHO) * np.eye(N_U)])
        # Prior: the affine term the linearisation drops, f_s(x_r, u_r) held over
        # one period (ZOH), is a known part of d (up to 0.16 1/s at p_CC = 0.7).
        self.d_residual = zoh(lin.a_c, lin.f_r[:, None], lin.dt_s)[1].ravel()
        self.d = self.d_residual.copy()
        self.armed = False  # correction and learning start once the errors stay in the gate
        self._inside = 0  # consecutive steps with every tracked error within the gate
        self._x_prev: np.ndarray | None = None  # measured state of the last step
        self._u_sent: np.ndarray | None = None  # command sent after it

    def rebase(self, lin: LinearModel, c_y: np.ndarray, u_min: np.ndarray,
               u_max: np.ndarray) -> OffsetFreeEstimator:
        """The estimator on a new linearisation (a reference change), keeping what it learnt.

        The learnt part d - d_residual (the plant/model mismatch) is kept, the
        known f_s residual is that of the new reference; the gate closes again,
        since a new transient starts.
        """
        new = OffsetFreeEstimator(lin, c_y, self.gain, self.max_shift, self.gate, u_min,
                                  u_max, self.gate_steps)
        new.d = new.d_residual + (self.d - self.d_residual)
        new._x_prev, new._u_sent = self._x_prev, self._u_sent
        return new

    def target(self, d: np.ndarray | None = None) -> TargetShift:
        """(dx_s, du_s) for the disturbance d (default: the current estimate).

        du_s is the minimum-norm solution of C_y (G du_s + h) = 0 when it lies in
        the box |du_s| <= max_shift, u_min <= u_r + du_s <= u_max; otherwise the
        box-constrained least-squares solution of the same equations with a small
        Tikhonov term (`_RHO`) that keeps the choice of the free direction. dx_s
        = G du_s + h always, so the steady-state equation holds exactly.
        """
        dv = self.d if d is None else np.asarray(d, dtype=float)
        h = self._inv @ dv
        du = self._t_u @ dv
        limited = bool(np.any(du < self._box_lo) or np.any(du > self._box_hi))
        if limited:
            res = scipy.optimize.lsq_linear(
                self._lsq_a, np.concatenate([-(self.c_y @ h), np.zeros(N_U)]),
                bounds=(self._box_lo, self._box_hi), method="bvls")
            du = np.clip(res.x, self._box_lo, self._box_hi)
        return TargetShift(self.g_ss @ du + h, du, limited)

    def update(self, x: np.ndarray) -> TargetShift:
        """Take the measured state x (absolute), update the estimate, return the target.

        The prediction error needs the previous state and the command sent
        after it (`record_command`), so the first step after `reset` only
        records x. Nothing is corrected (zero target, the plain MPC) until
        every tracked error |C_y dx| has stayed within `gate` for `gate_steps`
        consecutive steps; from then on (a latch, until the next reference)
        the estimate, starting from the prior, is updated and the target
        applied. During the start transient the state is tens of % away and
        the one-step error measures the nonlinearity of f_s over that
        excursion and the transient itself, not the constant mismatch near
        the reference.
        """
        self.armed, self._inside, self.d = self._advanced(x)
        self._x_prev = np.array(x, dtype=float)
        self._u_sent = None
        return self.target() if self.armed else TargetShift.zero()

    def skip(self, x: np.ndarray) -> None:
        """Take the measured state x without learning from it or counting it inside the gate.

        For a step on which the controller did not use this estimator's model (the
        operating-point model of robust_mpc.py, far from the reference): the
        one-step error of the reference's model there is its nonlinearity, not the
        mismatch d stands for, so d is kept and the gate count restarts; the next
        `update` predicts from x and the command recorded after it.
        """
        self._inside = 0
        self._x_prev = np.array(x, dtype=float)
        self._u_sent = None

    def preview(self, x: np.ndarray) -> TargetShift:
        """The target `update(x)` would return now, changing nothing (a hand-over
        computes the first step's command before that step)."""
        armed, _, d = self._advanced(x)
        return self.target(d) if armed else TargetShift.zero()

    def _advanced(self, x: np.ndarray) -> tuple[bool, int, np.ndarray]:
        """(armed, steps inside the gate, d) once x is taken in, without storing them."""
        lin = self.lin
        armed, inside_n, d = self.armed, self._inside, self.d
        if not armed:
            inside = float(np.max(np.abs(self.c_y @ (x - lin.x_r)))) <= self.gate
            inside_n = inside_n + 1 if inside else 0
            armed = inside_n >= self.gate_steps
        if armed and self._x_prev is not None and self._u_sent is not None:
            pred = lin.a_d @ (self._x_prev - lin.x_r) + lin.b_d @ (self._u_sent - lin.u_r)
            d_k = (x - lin.x_r) - pred
            d = d + self.gain * (d_k - d)
        return armed, inside_n, d

    def record_command(self, u: np.ndarray) -> None:
        """The command actually sent this step (after clipping): the next update's du."""
        self._u_sent = np.array(u, dtype=float)
