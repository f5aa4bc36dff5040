"""The operating points, the nominal setpoint and the run window: one definition for the bench.

Every script, campaign, tuner and test takes these names from here, so that a
point or a window is never written twice. The nominal setpoint itself is the
preprocessor's (`lpre_preproc.setpoint.NOMINAL_SETPOINT`, DESIGN.md "Vectors"),
the window the start sequence's (`lpre_plant.model.start_sequence`).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from lpre_controller.bench.schedule import default_profile
from lpre_plant.model.start_sequence import CONTINUOUS_PHASE_END_S, CONTINUOUS_PHASE_START_S
from lpre_preproc.setpoint import NOMINAL_SETPOINT as _NOMINAL

__all__ = [
    "Setpoint4",
    "NOMINAL_SETPOINT",
    "OPERATING_POINTS",
    "POINT_NAMES",
    "point_setpoint",
    "RUN_START_S",
    "RUN_END_S",
    "HOLD_FROM_S",
    "THROTTLE_END_S",
]

#: (p_CC_r, MR_PI_r, MR_CC_r, MR_GG_r), DESIGN.md order.
Setpoint4 = tuple[float, float, float, float]

#: The nominal point (DESIGN.md: p_CC_r = 1, MR_PI_r = 5.25, MR_CC_r = 6, MR_GG_r = 1).
NOMINAL_SETPOINT: Setpoint4 = (_NOMINAL.p_cc_r, _NOMINAL.mr_pi_r, _NOMINAL.mr_cc_r,
                               _NOMINAL.mr_gg_r)


def _at(p_cc: float) -> Setpoint4:
    return (p_cc, *NOMINAL_SETPOINT[1:])


#: The seed paper's three points (Sec. 4, Table 1): nominal, minimum (p_CC_r = 0.7) and
#: maximum (1.2) of the operating range, all at the nominal mixture ratios.
OPERATING_POINTS: Mapping[str, Setpoint4] = MappingProxyType({
    "nominal": NOMINAL_SETPOINT,
    "minimum": _at(0.7),
    "maximum": _at(1.2),
})
POINT_NAMES: tuple[str, ...] = tuple(OPERATING_POINTS)

#: The continuous phase the KPIs score (seed paper Sec. 2 and 4) [s].
RUN_START_S = CONTINUOUS_PHASE_START_S
RUN_END_S = CONTINUOUS_PHASE_END_S
#: From this time on every constraint must hold (seed paper Sec. 4: 1.9 s) [s].
HOLD_FROM_S = 1.9
#: The end of the default throttle profile, where a throttle run stops [s].
THROTTLE_END_S = default_profile().points[-1][0]


def point_setpoint(name: str) -> Setpoint4:
    """The setpoint of a named operating point; ValueError naming the known ones."""
    try:
        return OPERATING_POINTS[name]
    except KeyError:
        raise ValueError(f"unknown operating point {name!r}; known: "
                         f"{', '.join(POINT_NAMES)}") from None
