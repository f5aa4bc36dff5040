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

__all__ = ["BaselineBase"]



class BaselineBase:
    """Reference handling, command limiting and status of a baseline controller.

    Subclasses implement `_on_reset()` and `_command(x, dx) -> (u_unclipped)`
    and may look at `self._clipped` after limiting (anti-windup).
    """

    name = "baseline"
    settings_type: type[Any] = object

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

    def reset(self, x_r: Any, u_r: Any, u_prev: Any | None = None) -> None:
        """Take a reference (x_r 12, u_r 5) and the command in force (default u_r)."""
        self.x_r, self.u_r = check_reference(x_r, u_r)
        u_p = self.u_r if u_prev is None else check_vector("u_prev", u_prev, N_U)
        self._u_prev = np.clip(u_p, self.inputs.u_min, self.inputs.u_max)
        self._has_reference = True
        self._on_reset()

    def set_reference(self, reference: Any, u_prev: Any | None = None) -> None:
        x_r, u_r = split_reference(reference)
        self.reset(x_r, u_r, self._u_prev if u_prev is None else u_prev)

    @property
    def u_prev(self) -> np.ndarray:
        return self._u_prev.copy()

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
        u = self._limit(self._command(xv, xv - self.x_r))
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
