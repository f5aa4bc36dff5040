"""Decentralised PID baseline (seed paper Sec. 4.1), one loop per tracked quantity.

Pairing (physical roles, checked with the relative gain array, RGA, of the
steady-state gains of the linearised f_s from the sections to p_CC, MR_CC,
MR_GG and MR_PI):
* p_CC  <- A_VGH: the GG fuel valve sets the GG flow, hence the turbine
  power, the pump speeds and the chamber pressure;
* MR_CC <- A_VCH: the main fuel valve sets the chamber fuel flow against
  the oxidiser flow;
* MR_GG <- A_VGO: the GG oxidiser valve sets the GG mixture ratio (its
  temperature);
* MR_PI <- A_VCO: the main oxidiser valve carries most of the engine's LOX,
  so it sets the engine's total LOX against LH2 balance;
* A_VGC is held at its reference section u_r (feed-forward only).
The RGA diagonal of this pairing is (0.44, 6.87, 0.45, 6.11) at p_CC = 1,
(0.41, 6.99, 0.32, 6.42) at 0.7 and (0.48, 7.01, 0.41, 5.94) at 1.2, and the
low-gain integral loop G diag(1/g_ii) has eigenvalues in the right half plane
throughout (min real part 0.08): decentralised integral control is possible.
MR_CC <- VCO and MR_PI <- VGC, tried first, give RGA elements of -22 and
drift to saturation (docs/controllers.md). Of all 120 structures (held valve,
pairing) the one with the RGA diagonal closest to one, by the sum of (ln lambda_ii)^2
over the three points (VCH held: p_CC <- VCO, MR_CC <- VGH, MR_GG <- VGC,
MR_PI <- VGO), has an eigenvalue of G diag(1/g_ii) near -5 at the three points (not
integral-controllable); 16 structures are integral-controllable at all three, and
this pairing, one of them (4th by that measure), is kept for its physical roles
(`baselines.pairing`, `scripts/pairing.py` prints the table). Its slow direction
(eigenvalue 0.08 against up to 1.8) is removed by the static decoupler `decoupler`
(in use): D = G_p^{-1} diag(G_p) of the paired
4 x 4 steady-state gain G_p between the loops' outputs and the valves, so each
loop sees only its own steady-state gain; back-calculation maps the clipped
part back to the loops through D^{-1}.

Errors are written linearly in the dimensional flows (`setpoint_rows`) so
that they stay finite at the low flows of the start of the continuous phase.
Each loop is a PI(D) with derivative on the filtered measurement and
back-calculation anti-windup; its proportional gain is loop_gain / |g| with
g the steady-state gain of the paired channel of the linearisation at the
reference (sign included), so the loops follow the operating point. The
commands are clipped to the section bounds and rate limits; the state
constraints are unknown to it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lpre_controller.baselines.base import BaselineBase
from lpre_controller.errors import ControllerError
from lpre_controller.linear import linearise, setpoint_rows
from lpre_controller.settings import N_U, N_X, PIDSettings

__all__ = ["PIDController", "build_pid", "PAIRING"]

# (loop name, index of the paired section in u)
PAIRING: tuple[tuple[str, int], ...] = (
    ("p_CC", 2),  # A_VGH
    ("MR_CC", 0),  # A_VCH
    ("MR_GG", 3),  # A_VGO
    ("MR_PI", 1),  # A_VCO
)
HELD = 4  # A_VGC stays at u_r


class PIDController(BaselineBase):
    """Four decentralised PI(D) loops with anti-windup (pairing in the module docstring)."""

    settings_type = PIDSettings
    name = "pid"
    bias_on_hand_over = True  # the held valve's gap (no integrator there)

    def __init__(self, model: Any, settings: PIDSettings | None = None,
                 limits: Any | None = None) -> None:
        super().__init__(model, settings, limits)
        self._c = np.zeros((4, N_X))
        self.kp = np.zeros(4)
        self._integ = np.zeros(4)
        self._y_filt = np.zeros(4)
        self._d_prev = np.zeros(4)
        self._u_unclipped = np.zeros(N_U)
        self._e = np.zeros(4)
        self._dec: np.ndarray | None = None  # static decoupler (settings.decoupler)

    def _on_reset(self) -> None:
        st = self.settings
        self.lin = linearise(self.model, self.x_r, self.u_r, st.dt_s)
        self._c = setpoint_rows(self.model.scaling, self.x_r)
        dc = self.lin.dc_gain()
        g = np.array([self._c[i] @ dc[:, j] for i, (_, j) in enumerate(PAIRING)])
        if np.any(np.abs(g) < 1e-12):
            raise ControllerError(f"PID: a paired channel has no steady-state gain: {g}")
        # e = r - y, so the controller gain carries the sign of the plant gain
        self.kp = np.asarray(st.loop_gain) / np.abs(g) * np.sign(g)
        self._dec = None
        if st.decoupler:
            cols = [j for _, j in PAIRING]
            g_sq = self._c @ dc[:, cols]  # rows: loops, columns: their paired valves
            self._dec = np.linalg.solve(g_sq, np.diag(np.diag(g_sq)))
        self._integ = np.zeros(4)
        self._y_filt = self._c @ self.x_r
        self._d_prev = np.zeros(4)

    def _on_hand_over(self, x: np.ndarray) -> np.ndarray:
        """Bumpless transfer: integrators such that the first unclipped command is u_prev.

        The derivative filter starts at the measured outputs (no derivative kick
        at the first step, which sees the same x), and each loop's integrator
        takes what its output v_i must be for the paired valves to receive
        u_prev, minus its proportional part at x: through the decoupler, v =
        D^{-1} (u_prev - u_r) on the paired valves (D is invertible), so those
        four are matched exactly (the least-squares fit over the five valves).
        The held valve A_VGC has no integrator: its gap u_r - u_prev is returned
        and cancelled by the decaying bias of `BaselineBase.hand_over` (outside
        the loops, so the anti-windup never sees it). The anti-windup acts
        from the first step as usual.
        """
        cols = [j for _, j in PAIRING]
        self._y_filt = self._c @ x
        e = -(self._c @ (x - self.x_r))
        dv = self._u_prev[cols] - self.u_r[cols]
        v = dv if self._dec is None else np.linalg.solve(self._dec, dv)
        self._integ = v - self.kp * e
        gap = np.zeros(N_U)
        gap[HELD] = self.u_r[HELD] - self._u_prev[HELD]
        return gap

    def _command(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        st = self.settings
        y = self._c @ x
        e = -(self._c @ dx)
        self._e = e
        a = st.dt_s / (st.derivative_filter_s + st.dt_s)
        y_f = self._y_filt + a * (y - self._y_filt)
        d = -self.kp * np.asarray(st.td_s) * (y_f - self._y_filt) / st.dt_s
        self._y_filt = y_f
        u = self.u_r.copy()
        v = self.kp * e + self._integ + d  # the loops' outputs
        if self._dec is None:
            for i, (_, j) in enumerate(PAIRING):
                u[j] += v[i]
        else:
            u[[j for _, j in PAIRING]] += self._dec @ v
        self._u_unclipped = u
        return u

    def _after_limit(self, x: np.ndarray, u: np.ndarray) -> None:
        st = self.settings
        cols = [j for _, j in PAIRING]
        excess = u[cols] - self._u_unclipped[cols]  # what the limits took off, per valve
        if self._dec is not None:  # back to the loops' outputs
            excess = np.linalg.solve(self._dec, excess)
        for i in range(len(PAIRING)):
            back = excess[i] / st.antiwindup_s
            self._integ[i] += st.dt_s * (self.kp[i] * self._e[i] / st.ti_s[i] + back)


def build_pid(model: Any, settings: PIDSettings | None = None, limits: Any | None = None,
              x_r: Any | None = None, u_r: Any | None = None) -> PIDController:
    """A PID controller, reset at (x_r, u_r) (default: the nominal point)."""
    ctrl = PIDController(model, settings, limits)
    ctrl.reset(np.ones(N_X) if x_r is None else x_r, np.ones(N_U) if u_r is None else u_r)
    return ctrl
