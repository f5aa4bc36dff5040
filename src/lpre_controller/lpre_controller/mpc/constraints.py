"""The MPC's constraints as linear rows, in deviation variables at a reference.

Seed paper Sec. 3.2, problem (algo): state bounds (X), section bounds (U),
first-move and horizon sectional-velocity limits and mixture-ratio bounds as
linear inequalities in the flows. State-side rows are grouped in families
(one family per bound) so that the soft-constraint slacks can be shared.

On the absolute non-dimensional state x a row reads c'x <= b; at a reference
x_r it becomes c'dx <= b - c'x_r for dx = x - x_r.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lpre_controller.settings import N_X

__all__ = ["StateRows", "InputLimits", "state_rows", "input_limits", "measured_violation"]

_STATE_NAMES = (
    "omega_H", "omega_O", "p_CC", "p_GG", "p_LTH", "p_VGC",
    "mdot_LTH", "mdot_VCH", "mdot_VCO", "mdot_VGH", "mdot_VGO", "mdot_VGC",
)


@dataclass(frozen=True)
class StateRows:
    """State rows c_j'x <= b_j on the absolute non-dimensional state, one per family.

    names[j] names family j (e.g. "p_CC_max", "mdot_VCH_min", "MR_CC_max").
    """

    c: np.ndarray  # (n_rows, 12)
    b: np.ndarray  # (n_rows,)
    names: tuple[str, ...]

    def deviation_bounds(self, x_r: np.ndarray) -> np.ndarray:
        """Right-hand sides b - c x_r of the rows on dx = x - x_r."""
        return self.b - self.c @ x_r

    def residual(self, x: np.ndarray) -> np.ndarray:
        """c x - b for absolute states x (..., 12): positive where violated."""
        return np.asarray(x, dtype=float) @ self.c.T - self.b


@dataclass(frozen=True)
class InputLimits:
    """Section bounds and sectional-velocity limits (non-dimensional, [1/s])."""

    u_min: np.ndarray
    u_max: np.ndarray
    rate_max_1_s: np.ndarray

    def first_move_bounds(self, u_prev: np.ndarray, dt_s: float) -> tuple[np.ndarray,
                                                                        np.ndarray]:
        """[max(u_min, u_prev - rate dt), min(u_max, u_prev + rate dt)] (Sec. 3.2)."""
        lo = np.maximum(self.u_min, u_prev - self.rate_max_1_s * dt_s)
        hi = np.minimum(self.u_max, u_prev + self.rate_max_1_s * dt_s)
        return lo, hi


def state_rows(limits: Any, scaling: Any) -> StateRows:
    """The state-side rows from `lpre_plant.model.limits`.

    Families: the finite upper bounds of `state_upper_bounds()` (turbopump
    speeds, p_CC, p_GG), non-negativity of every state (speeds, pressures and
    flows cannot be negative) and the six mixture-ratio rows of
    `mixture_ratio_rows` (unit-norm rows on the flows).
    """
    from lpre_plant.model.limits import mixture_ratio_rows

    rows: list[np.ndarray] = []
    bounds: list[float] = []
    names: list[str] = []
    ub = np.asarray(limits.state_upper_bounds(), dtype=float)
    for j in range(N_X):
        if np.isfinite(ub[j]):
            e = np.zeros(N_X)
            e[j] = 1.0
            rows.append(e)
            bounds.append(float(ub[j]))
            names.append(f"{_STATE_NAMES[j]}_max")
    for j in range(N_X):
        e = np.zeros(N_X)
        e[j] = -1.0
        rows.append(e)
        bounds.append(0.0)
        names.append(f"{_STATE_NAMES[j]}_min")
    g, h, mr_names = mixture_ratio_rows(scaling, limits)
    for gi, hi, name in zip(g, h, mr_names, strict=True):
        rows.append(np.asarray(gi, dtype=float))
        bounds.append(float(hi))
        names.append(str(name))
    return StateRows(c=np.array(rows), b=np.array(bounds), names=tuple(names))


def input_limits(limits: Any) -> InputLimits:
    """Section bounds and sectional-velocity limits from `lpre_plant.model.limits`."""
    return InputLimits(
        u_min=np.asarray(limits.u_min, dtype=float).copy(),
        u_max=np.asarray(limits.u_max, dtype=float).copy(),
        rate_max_1_s=np.asarray(limits.u_rate_max, dtype=float).copy(),
    )


def measured_violation(rows: StateRows, inputs: InputLimits, x: np.ndarray,
                       u: np.ndarray) -> float:
    """Largest violation (>= 0) of the state rows at x and the section bounds at u.

    Finite even at the start of the continuous phase, where the mixture
    ratios themselves are undefined (the MR rows are linear in the flows).
    """
    r = rows.residual(x)
    v = max(float(np.max(r)), float(np.max(inputs.u_min - u)), float(np.max(u - inputs.u_max)))
    return max(v, 0.0)

