"""The setpoint of the preprocessor and the envelope of setpoints it accepts.

A setpoint is the four reference commands of the seed paper (Sec. 3.1):
the non-dimensional chamber pressure p_CC_r and the mixture ratios MR_PI_r,
MR_CC_r, MR_GG_r (ratios of dimensional oxidiser to fuel flows). Its order
is DESIGN.md's and the /lpre/setpoint message's.

`parse_setpoint` turns user input (a sequence, an array or a `Setpoint`) into
a checked `Setpoint` and raises `SetpointError` with a readable reason for a
wrong size, a non-finite value or a value outside the envelope. Whether the
engine has an equilibrium there is decided later, by the solver.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from lpre_preproc.errors import SetpointError

__all__ = [
    "NOMINAL_SETPOINT",
    "SETPOINT_NAMES",
    "Setpoint",
    "SetpointEnvelope",
    "default_envelope",
    "parse_setpoint",
]

#: Element names, as on /lpre/setpoint (lpre_plant.graph.contract.SETPOINT_NAMES).
SETPOINT_NAMES: tuple[str, ...] = ("p_CC_r", "MR_PI_r", "MR_CC_r", "MR_GG_r")


@dataclass(frozen=True)
class Setpoint:
    """Chamber pressure (non-dimensional by the nominal 100 bar) and three mixture ratios."""

    p_cc_r: float
    mr_pi_r: float
    mr_cc_r: float
    mr_gg_r: float

    def as_array(self) -> np.ndarray:
        return np.array([self.p_cc_r, self.mr_pi_r, self.mr_cc_r, self.mr_gg_r])

    @classmethod
    def from_array(cls, values) -> Setpoint:
        p_cc, mr_pi, mr_cc, mr_gg = (float(v) for v in values)
        return cls(p_cc, mr_pi, mr_cc, mr_gg)

    def describe(self) -> str:
        """`p_CC_r 1.2, MR_PI_r 5.25, MR_CC_r 6, MR_GG_r 1` (for messages)."""
        pairs = zip(SETPOINT_NAMES, self.as_array(), strict=True)
        return ", ".join(f"{name} {value:.6g}" for name, value in pairs)


#: The seed paper's nominal point (Sec. 4): 100 bar, MR_PI 5.25, MR_CC 6, MR_GG 1.
NOMINAL_SETPOINT = Setpoint(1.0, 5.25, 6.0, 1.0)


@dataclass(frozen=True)
class SetpointEnvelope:
    """Closed ranges (lo, hi) of each setpoint element that the preprocessor accepts.

    Defaults: the mixture-ratio bands are the operational limits of
    `lpre_plant.model.limits.OperationalLimits` (MR_CC 5..7, MR_GG 0.8..1.2,
    MR_PI 4.5..6); the pressure band is 0.6..1.3, wider than the 0.7..1.2
    operating range of DESIGN.md, up to the 130 bar structural limit, so that
    points just outside the operating range are judged by the physics (valve
    openings, speeds) rather than refused outright. Inside the envelope not
    every combination has an equilibrium; docs/preprocessor.md maps where it has.
    """

    p_cc_r: tuple[float, float] = (0.6, 1.3)
    mr_pi_r: tuple[float, float] = (4.5, 6.0)
    mr_cc_r: tuple[float, float] = (5.0, 7.0)
    mr_gg_r: tuple[float, float] = (0.8, 1.2)

    def __post_init__(self) -> None:
        for f in fields(self):
            lo, hi = getattr(self, f.name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < hi):
                raise SetpointError(f"envelope {f.name} must satisfy 0 < lo < hi, got {(lo, hi)}")

    def ranges(self) -> tuple[tuple[float, float], ...]:
        """The four ranges in setpoint order."""
        return (self.p_cc_r, self.mr_pi_r, self.mr_cc_r, self.mr_gg_r)

    def widths(self) -> np.ndarray:
        return np.array([hi - lo for lo, hi in self.ranges()])


def default_envelope() -> SetpointEnvelope:
    """A fresh default envelope."""
    return SetpointEnvelope()


def parse_setpoint(values, envelope: SetpointEnvelope | None = None) -> Setpoint:
    """Check `values` (4 numbers or a Setpoint) and return the Setpoint.

    Raises SetpointError naming what is wrong: the element count, the
    non-finite elements, or the first element outside its envelope range.
    """
    env = default_envelope() if envelope is None else envelope
    if isinstance(values, Setpoint):
        arr = values.as_array()
    else:
        if isinstance(values, (str, bytes)) or not isinstance(values, (Sequence, np.ndarray)):
            raise SetpointError(
                f"setpoint must be {len(SETPOINT_NAMES)} numbers "
                f"({', '.join(SETPOINT_NAMES)}), got {type(values).__name__}"
            )
        try:
            arr = np.asarray(values, dtype=float)
        except (TypeError, ValueError) as err:
            raise SetpointError(f"setpoint must be numbers: {err}") from err
        if arr.shape != (len(SETPOINT_NAMES),):
            raise SetpointError(
                f"setpoint must have {len(SETPOINT_NAMES)} elements "
                f"({', '.join(SETPOINT_NAMES)}), got {arr.size}"
            )
    bad = [f"{n}={v!r}" for n, v in zip(SETPOINT_NAMES, arr.tolist(), strict=True)
           if not math.isfinite(v)]
    if bad:
        raise SetpointError(f"setpoint must be finite, got {', '.join(bad)}")
    for name, value, (lo, hi) in zip(SETPOINT_NAMES, arr.tolist(), env.ranges(), strict=True):
        if not lo <= value <= hi:
            raise SetpointError(f"{name} {value:.6g} is outside {lo:g}..{hi:g}")
    return Setpoint.from_array(arr)
