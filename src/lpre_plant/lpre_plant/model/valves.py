"""Valve characteristics: angle to section and its exact inverse (the conversion block).

Each control valve has a static, monotone map from its angle alpha [rad] to
its non-dimensional section u = A / A_nominal (seed paper Sec. 3; forms from
`shared/reference/engine-data.md`):

* VCH, VCO (main valves): butterfly, A/A_max = 1 - cos(alpha), alpha in [0, pi/2].
* VGH, VGO (GG valves): full-bore ball valve, the overlap of two equal circles
  whose centre distance is 2 r cos(phi), phi = (pi/2) alpha/alpha_max:
  A/A_max = (2 phi - sin 2 phi) / pi.
* VGC (LOX-turbine hot-gas valve): A/A_max ~ x^0.8 with x = alpha/alpha_max,
  regularised at x = 0 so its slope is finite.

`section()` accepts floats, numpy arrays or CasADi symbols (the plant uses it
symbolically); `angle()` is its exact inverse on numpy input (closed forms for
butterfly and hot-gas valve, Newton's method to machine precision for the ball);
`angles_from_sections` does the same on Python floats for one command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from lpre_plant.errors import ModelError
from lpre_plant.model.scaling import VALVES

__all__ = [
    "ValveSpec",
    "VALVE_SPECS",
    "section",
    "angle",
    "sections_from_angles",
    "angles_from_sections",
    "section_max",
    "section_rate_max",
    "nominal_angles",
]

_HOT_GAS_EXPONENT = 0.8  # engine-data.md: hot-gas valve A ~ x^0.8
_HOT_GAS_EPS = 1e-3  # regularisation of x^0.8 at x = 0 [-]


@dataclass(frozen=True)
class ValveSpec:
    """One control valve: its characteristic type, stroke and nominal opening."""

    name: str
    kind: str  # "butterfly" | "ball" | "hot_gas"
    alpha_max_rad: float  # full opening angle
    alpha_nominal_rad: float  # angle giving the nominal section (u = 1)
    stroke_time_s: float  # full stroke at the rate limit (engine-data: 0.3-1 s)

    def __post_init__(self) -> None:
        if self.kind not in _OPENING:
            raise ModelError(f"valve {self.name}: unknown kind {self.kind!r}, expected one of "
                             f"{sorted(_OPENING)}")
        if not 0.0 < self.alpha_nominal_rad < self.alpha_max_rad:
            raise ModelError(f"valve {self.name}: nominal angle must lie in (0, alpha_max)")
        if self.stroke_time_s <= 0.0:
            raise ModelError(f"valve {self.name}: stroke time must be > 0")

    def opening(self, alpha):
        """A / A_max for angle alpha (numbers or CasADi symbols)."""
        return _OPENING[self.kind](alpha / self.alpha_max_rad)

    @property
    def u_max(self) -> float:
        """Non-dimensional section at full opening (A_max / A_nominal)."""
        return 1.0 / float(self.opening(self.alpha_nominal_rad))

    @property
    def alpha_rate_max_rad_s(self) -> float:
        return self.alpha_max_rad / self.stroke_time_s

    @property
    def u_rate_max_per_s(self) -> float:
        """Maximum sectional velocity used as a constraint: full range per stroke time."""
        return self.u_max / self.stroke_time_s


def _butterfly(x):
    return 1.0 - ca.cos(0.5 * math.pi * x)


def _ball(x):
    phi = 0.5 * math.pi * x
    return (2.0 * phi - ca.sin(2.0 * phi)) / math.pi


def _hot_gas(x):
    e = _HOT_GAS_EPS
    k = _HOT_GAS_EXPONENT
    return ((x + e) ** k - e**k) / ((1.0 + e) ** k - e**k)


_OPENING = {"butterfly": _butterfly, "ball": _ball, "hot_gas": _hot_gas}

# Nominal openings [est]: main valves at 50 deg of 90, so that opening them
# (u up to 2.8) lowers the feed losses enough for the turbopumps to reach
# p_CC = 1.2 at the fixed mixture ratios (docs/model.md, "throttling"); GG ball
# valves at 70 % and VGC at 60 % of stroke. Stroke 0.5 s, inside the
# 0.3-1 s of engine-data.md.
VALVE_SPECS: tuple[ValveSpec, ...] = (
    ValveSpec("VCH", "butterfly", math.pi / 2, math.radians(50.0), 0.5),
    ValveSpec("VCO", "butterfly", math.pi / 2, math.radians(50.0), 0.5),
    ValveSpec("VGH", "ball", math.pi / 2, 0.7 * math.pi / 2, 0.5),
    ValveSpec("VGO", "ball", math.pi / 2, 0.7 * math.pi / 2, 0.5),
    ValveSpec("VGC", "hot_gas", math.pi / 2, 0.6 * math.pi / 2, 0.5),
)
if tuple(v.name for v in VALVE_SPECS) != VALVES:
    raise ModelError("VALVE_SPECS must follow the section order of scaling.VALVES")


def section(spec: ValveSpec, alpha):
    """Non-dimensional section u of one valve at angle alpha."""
    return spec.opening(alpha) * spec.u_max


# Per-valve constants of the inverse, computed once: `u_max` evaluates the
# characteristic, and the conversion runs every control period.
_U_MAX: tuple[float, ...] = tuple(s.u_max for s in VALVE_SPECS)
_ALPHA_MAX: tuple[float, ...] = tuple(s.alpha_max_rad for s in VALVE_SPECS)
_HOT_GAS_SPAN = (1.0 + _HOT_GAS_EPS) ** _HOT_GAS_EXPONENT - _HOT_GAS_EPS**_HOT_GAS_EXPONENT
_HOT_GAS_OFFSET = _HOT_GAS_EPS**_HOT_GAS_EXPONENT
_SECTION_TOL = 1e-12  # sections this far outside [0, u_max] are rounding, not errors

# The ball valve's inverse: f(x) = x - sin(pi x)/pi = a on [0, 1].
#
# f is increasing and convex on [0, 1] (f' = 1 - cos(pi x) >= 0, f'' = pi sin(pi x)
# >= 0), so Newton's method started at or above the root falls monotonically
# onto it: no bracketing needed (Newton replaced 60 bisections: the conversion
# node runs this every 10 ms). The start is an upper bound of the root that
# stays close to it even where the root is triple (a -> 0): f >= (pi^2 x^3 / 6)
# (1 - (pi x)^2 / 20) on [0, 1] (an alternating series with decreasing terms), so
# x_hi = (12 a / pi^2)^(1/3) has f(x_hi) >= 2 a (1 - (pi x_hi)^2 / 20) >= a while
# x_hi <= sqrt(10)/pi; above 1 the start is 1 (f(1) = 1 >= a). x_hi is within
# 2^(1/3) of the root, so Newton needs 6 steps at most over [0, 1], at any a
# down to 1e-300 (started at 1, the triple root made convergence linear: 28
# steps at a = 1e-12, and the old cap of 200 stopped short below a ~ 1e-102).
# Both f and f' lose their digits to cancellation at small x: f' is written
# 2 sin^2(pi x / 2), and f below x = 0.4 by its Taylor series, nested in
# y = (pi x)^2, to x^19: the first omitted term is 7e-18 of f at x = 0.4, and
# above 0.4 the direct form's rounding (~1e-16 of x) moves a Newton step by
# under 4e-16 of x (f' >= 0.69 there), below the stopping tolerance. (With the
# direct form down to x = 0.05 and a series to x^9 below it, f carried errors of
# up to ~6e-14 of itself on either side of x = 0.05 (the series' truncation
# below, cancellation above): x came out up to ~130 ulp off the root there, and
# for a in ~2e-4..8e-3 Newton never met the 1e-15 test and ran its 200 steps.)
_BALL_SERIES_BELOW = 0.4
_BALL_START = 12.0 / math.pi**2
_BALL_STEP_TOL = 1e-15  # a step below 1e-15 of x: converged to the last bits
# 6 steps suffice over [0, 1] (tests/plant/model/test_valves.py counts them); the
# cap only bounds the loop should that bound ever fail.
_BALL_MAX_STEPS = 50


def _ball_series(px: float) -> float:
    """pi f(x) from px = pi x by the series (notes above)."""
    y = px * px
    return px**3 / 6.0 * (1.0 - y / 20.0 * (1.0 - y / 42.0 * (1.0 - y / 72.0 * (
        1.0 - y / 110.0 * (1.0 - y / 156.0 * (1.0 - y / 210.0 * (1.0 - y / 272.0 * (
            1.0 - y / 342.0))))))))


def _ball_inverse(a: float, max_steps: int = _BALL_MAX_STEPS) -> float:
    """x in [0, 1] with f(x) = a for the ball valve, a in [0, 1] (Newton, notes above)."""
    if not a > 0.0:
        return 0.0
    x = min(1.0, math.cbrt(_BALL_START * a))
    for _ in range(max_steps):
        px = math.pi * x
        f = (_ball_series(px) / math.pi if x < _BALL_SERIES_BELOW
             else x - math.sin(px) / math.pi) - a
        s = math.sin(0.5 * px)
        slope = 2.0 * s * s
        step = f / slope if slope > 0.0 else 0.0
        x = max(x - step, 0.0)
        if abs(step) <= _BALL_STEP_TOL * max(x, 1e-300):
            break
    return x


def _butterfly_inverse(a: float) -> float:
    return math.acos(1.0 - a) / (0.5 * math.pi)


def _hot_gas_inverse(a: float) -> float:
    return (a * _HOT_GAS_SPAN + _HOT_GAS_OFFSET) ** (1.0 / _HOT_GAS_EXPONENT) - _HOT_GAS_EPS


_SCALAR_INVERSE = {"butterfly": _butterfly_inverse, "ball": _ball_inverse,
                   "hot_gas": _hot_gas_inverse}
_INVERSE_BY_VALVE = tuple(_SCALAR_INVERSE[s.kind] for s in VALVE_SPECS)


def _invert_opening(spec: ValveSpec, a: np.ndarray) -> np.ndarray:
    """x in [0, 1] with opening(x * alpha_max) = a, a in [0, 1] (numpy; the same
    operations as the scalar inverses above, element by element)."""
    if spec.kind == "butterfly":
        return np.arccos(1.0 - a) / (0.5 * math.pi)
    if spec.kind == "hot_gas":
        return (a * _HOT_GAS_SPAN + _HOT_GAS_OFFSET) ** (1.0 / _HOT_GAS_EXPONENT) - _HOT_GAS_EPS
    # Ball: `_ball_inverse` on every element, one Newton iteration for one command and
    # a batch alike (no production caller converts batches: the runners and the
    # conversion node take one command a control period)
    a = np.asarray(a, dtype=float)
    return np.array([_ball_inverse(v) for v in a.ravel().tolist()]).reshape(a.shape)


def angle(spec: ValveSpec, u) -> np.ndarray:
    """Angle [rad] giving the non-dimensional section u (exact inverse of `section`).

    Raises ModelError for sections outside [0, u_max] or non-finite ones; the
    caller clamps beforehand when it wants saturation.
    """
    u = np.asarray(u, dtype=float)
    if not np.all(np.isfinite(u)):
        raise ModelError(f"valve {spec.name}: section must be finite, got {u}")
    tol = _SECTION_TOL
    if np.any(u < -tol) or np.any(u > spec.u_max + tol):
        raise ModelError(
            f"valve {spec.name}: section {np.ravel(u)} outside 0..{spec.u_max:.4f}"
        )
    a = np.clip(u / spec.u_max, 0.0, 1.0)
    # the clip only removes rounding: the hot-gas law's inverse gives -3e-19 at a = 0,
    # which the valve-travel check of /lpre/valve_angles_cmd (>= 0) would refuse
    return np.clip(_invert_opening(spec, a), 0.0, 1.0) * spec.alpha_max_rad


def sections_from_angles(alpha) -> np.ndarray:
    """The 5 non-dimensional sections from the 5 angles (numpy)."""
    alpha = np.asarray(alpha, dtype=float)
    if alpha.shape[-1] != len(VALVE_SPECS):
        raise ModelError(f"expected {len(VALVE_SPECS)} valve angles, got {alpha.shape[-1]}")
    return np.stack(
        [
            np.asarray(section(s, alpha[..., i]), dtype=float).reshape(alpha[..., i].shape)
            for i, s in enumerate(VALVE_SPECS)
        ],
        axis=-1,
    )


def angles_from_sections(u, clamp: bool = False) -> np.ndarray:
    """The 5 angles from the 5 non-dimensional sections (numpy).

    With clamp=True sections are first saturated to [0, u_max] (the
    conversion node does this and reports it); otherwise out-of-range raises.
    """
    u = np.asarray(u, dtype=float)
    if u.shape[-1] != len(VALVE_SPECS):
        raise ModelError(f"expected {len(VALVE_SPECS)} valve sections, got {u.shape[-1]}")
    if u.ndim == 1:
        # One command (the conversion node's and the runners' case, every control
        # period): `angle` valve by valve on Python floats, ~1/30 of its cost on
        # numpy 0-d arrays (docs/model.md). Input `angle` would refuse goes on to
        # the numpy path below, which raises its errors.
        out = []
        for v, u_max, alpha_max, inverse in zip(u.tolist(), _U_MAX, _ALPHA_MAX,
                                                _INVERSE_BY_VALVE, strict=True):
            if not math.isfinite(v):
                break
            if clamp:
                v = min(max(v, 0.0), u_max)
            elif v < -_SECTION_TOL or v > u_max + _SECTION_TOL:
                break
            x = inverse(min(max(v / u_max, 0.0), 1.0))
            out.append(min(max(x, 0.0), 1.0) * alpha_max)  # the clip of `angle`
        else:
            return np.array(out)
    if clamp:
        if not np.all(np.isfinite(u)):
            raise ModelError("valve sections must be finite")
        u = np.clip(u, 0.0, section_max())
    return np.stack([angle(s, u[..., i]) for i, s in enumerate(VALVE_SPECS)], axis=-1)


def section_max() -> np.ndarray:
    """Upper section bounds u_max (5,), non-dimensional (full opening)."""
    return np.array([s.u_max for s in VALVE_SPECS])


def section_rate_max() -> np.ndarray:
    """Maximum sectional velocities (5,) [1/s], the MPC's rate constraints."""
    return np.array([s.u_rate_max_per_s for s in VALVE_SPECS])


def nominal_angles() -> np.ndarray:
    """Angles of the nominal sections u = 1 (5,) [rad]."""
    return np.array([s.alpha_nominal_rad for s in VALVE_SPECS])
