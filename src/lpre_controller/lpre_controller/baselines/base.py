"""Pieces the baseline controllers share: command limiting and the status report.

The baselines (open loop, PID, LQR) know nothing of the state constraints
(seed paper Sec. 4.1); their commands are only kept inside the section
bounds and the sectional-velocity limits, like every command sent to the
valves.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from lpre_controller.errors import ControllerError
from lpre_controller.linear import check_reference, check_vector
from lpre_controller.mpc.constraints import (
    InputLimits,
    StateRows,
    input_limits,
    measured_violation,
    state_rows,
)
from lpre_controller.protocol import ControllerStatus, StatusCode, split_reference
from lpre_controller.settings import N_U, N_X

__all__ = ["BaselineBase", "HAND_OVER_DECAY_S"]

# Time constant of the hand-over bias [s] (`BaselineBase.hand_over`). Nominal engine,
# LQR (whose whole first-step gap is closed by the bias): with 0.01, 0.02, 0.05, 0.1,
# 0.2 s the first 0.1 s after a 1.5 s hand-over has 4, 2, 0, 0, 0 rate-limited moves
# (5 without hand-over), the integrated tracking error of the first 0.3 s is +1, +1,
# +4, +9, +14 % and p_CC settles within 1 % at 1.75, 1.75, 1.77, 1.82, 1.92 s (1.74);
# after a 1.2 s hand-over 7, 6, 2, 0, 0 moves (7), +4, +5, +8, +14, +21 %, 1.74 s for
# all up to 0.05 s, then 1.75, 1.80 s. 0.05 s: the shortest that removes the bump.
# The PID's bias only carries the held valve's gap; the value hardly matters there.
HAND_OVER_DECAY_S = 0.05


class BaselineBase:
    """Reference handling, command limiting and status of a baseline controller.

    Subclasses implement `_on_reset()` and `_command(x, dx) -> (u_unclipped)`
    and may look at `self._clipped` after limiting (anti-windup); those with
    dynamic states implement `_on_hand_over(x)` (bumpless transfer).
    """

    name = "baseline"
    settings_type: type[Any] = object
    bias_on_hand_over = False  # cancel the hand-over residual with a decaying bias

    def __init__(self, model: Any, settings: Any | None = None, limits: Any | None = None
                 ) -> None:
        from lpre_plant.model.limits import nominal_limits

        self.settings: Any = self.settings_type() if settings is None else settings
        if not isinstance(self.settings, self.settings_type):
            raise ControllerError(f"settings: expected {self.settings_type.__name__}, got "
                                  f"{type(self.settings).__name__}")
        self.model = model
        self.dt_s = float(self.settings.dt_s)
        self.limits = nominal_limits() if limits is None else limits
        self.rows: StateRows = state_rows(self.limits, model.scaling)
        self.inputs: InputLimits = input_limits(self.limits)
        self.x_r = np.ones(N_X)
        self.u_r = np.ones(N_U)
        self._u_prev = np.ones(N_U)
        self._clipped = np.zeros(N_U, dtype=bool)
        self._has_reference = False
        # hand_over: what the unclipped first command is expected to differ from u_prev
        # by, and the decaying bias that closes the gap the dynamic states cannot
        # (None: no hand-over since the last reset, the step is exactly as without one).
        self.hand_over_gap = np.zeros(N_U)
        self.hand_over_decay_s = HAND_OVER_DECAY_S
        self._bias: np.ndarray | None = None

    def reset(self, x_r: Any, u_r: Any, u_prev: Any | None = None) -> None:
        """Take a reference (x_r 12, u_r 5) and the command in force (default u_r)."""
        self.x_r, self.u_r = check_reference(x_r, u_r)
        u_p = self.u_r if u_prev is None else check_vector("u_prev", u_prev, N_U)
        self._u_prev = np.clip(u_p, self.inputs.u_min, self.inputs.u_max)
        self._has_reference = True
        self.hand_over_gap = np.zeros(N_U)
        self._bias = None
        self._on_reset()

    def set_reference(self, reference: Any, u_prev: Any | None = None) -> None:
        x_r, u_r = split_reference(reference)
        self.reset(x_r, u_r, self._u_prev if u_prev is None else u_prev)

    @property
    def u_prev(self) -> np.ndarray:
        return self._u_prev.copy()

    def hand_over(self, x: Any, u_prev: Any) -> None:
        """Take over from the start sequencer at the measured state x with u_prev in force.

        Called once, after `reset` and before the first `step`. u_prev becomes the
        command the first step is rate-limited from (clipped to the section
        bounds), `_on_hand_over` sets the controller's dynamic states for a first
        command that continues u_prev and returns what it could not match; with
        `bias_on_hand_over` that residual is cancelled by a bias added to the
        command, which decays as exp(-t / hand_over_decay_s). Without this call
        nothing changes.
        """
        if not self._has_reference:
            raise ControllerError(f"{self.name}: hand_over needs a reference: call "
                                  "reset(x_r, u_r, u_prev) first")
        xv = check_vector("x", x, N_X)
        u_p = check_vector("u_prev", u_prev, N_U)
        self._u_prev = np.clip(u_p, self.inputs.u_min, self.inputs.u_max)
        gap = self._on_hand_over(xv)
        self._bias = None
        if self.bias_on_hand_over:
            self._bias = -gap
            gap = np.zeros(N_U)
        self.hand_over_gap = gap

    def _on_hand_over(self, x: np.ndarray) -> np.ndarray:
        """Initialise the dynamic states at x for a first command continuing self._u_prev;
        return the expected unclipped first command minus u_prev (what the structure
        leaves). Default: nothing to set, the first command is u_r."""
        return self.u_r - self._u_prev

    def _rate_step(self) -> np.ndarray:
        """The largest move of each section in one control period."""
        return np.asarray(self.inputs.rate_max_1_s, dtype=float) * self.dt_s

    def _on_reset(self) -> None:
        """Recompute whatever depends on the reference."""

    def _command(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _limit(self, u: np.ndarray) -> np.ndarray:
        """Clip to the section bounds and to u_prev +- rate dt; remember what was clipped."""
        lo, hi = self.inputs.first_move_bounds(self._u_prev, self.dt_s)
        out = np.clip(u, lo, hi)
        self._clipped = np.abs(out - u) > 0.0
        return out

    def step(self, x: Any, t: float) -> tuple[np.ndarray, ControllerStatus]:
        """One control step: measured state in, valve sections out."""
        t0 = time.perf_counter()
        if not self._has_reference:
            self.reset(self.x_r, self.u_r, self._u_prev)
        xv = check_vector("x", x, N_X)
        u_c = self._command(xv, xv - self.x_r)
        if self._bias is not None:  # only after a hand-over
            u_c = u_c + self._bias
            self._bias = self._bias * np.exp(-self.dt_s / self.hand_over_decay_s)
        u = self._limit(u_c)
        self._after_limit(xv, u)
        self._u_prev = u.copy()
        status = ControllerStatus(
            t_s=float(t), solve_time_ms=(time.perf_counter() - t0) * 1e3,
            status=StatusCode.OK, status_text="ok", cost=0.0,
            max_violation=measured_violation(self.rows, self.inputs, xv, u), slack=0.0,
            iterations=0, solver_path=self.name,
        )
        return u, status

    def _after_limit(self, x: np.ndarray, u: np.ndarray) -> None:
        """Update internal states (integrators) once the limited command is known."""
