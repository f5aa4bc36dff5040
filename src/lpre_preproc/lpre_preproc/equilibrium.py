"""The preprocessor: a setpoint in, the full-state equilibrium reference out.

Seed paper Sec. 3.1. The setpoint (p_CC_r, MR_PI_r, MR_CC_r, MR_GG_r) fixes
p_CC and the four valve flows in closed form (`flows.py`); the other seven
states and the five valve sections come from the equilibrium equations of
the complex model f_c, with the one degree of freedom they leave fixed by
least change of the sections from nominal (`kkt.py`). The result is checked
against the section strokes and the operational limits; a setpoint without an
admissible equilibrium is refused with the reason, and the reference in force
stays.

Start: the nominal point is an exact solution (x = 1, u = 1, zero
multipliers). Another setpoint is reached by continuation in setpoint space,
from the nearest point already solved (warm) or from nominal (cold); both end
at the same KKT point of the same deterministic problem.
"""

from __future__ import annotations

import enum
import time
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from lpre_plant.model.limits import OperationalLimits, evaluate_limits, nominal_limits
from lpre_plant.model.nlss import NLSS, build_fc
from lpre_plant.model.scaling import N_U, N_X, SECTION_NAMES, STATE_NAMES, mixture_ratios
from lpre_plant.model.valves import section_max
from lpre_preproc.errors import InfeasibleSetpoint, SetpointError
from lpre_preproc.flows import fixed_states
from lpre_preproc.kkt import (
    FREE_STATE_INDEX,
    N_EQ,
    N_Z,
    EquilibriumProblem,
    NewtonResult,
    NewtonSettings,
    build_problem,
    solve_kkt,
)
from lpre_preproc.setpoint import (
    NOMINAL_SETPOINT,
    Setpoint,
    SetpointEnvelope,
    default_envelope,
    parse_setpoint,
)

__all__ = [
    "REFERENCE_NAMES",
    "Preprocessor",
    "PreprocSettings",
    "Reference",
    "StartMode",
    "RESIDUAL_NAMES",
    "build_preprocessor",
    "equilibrium_residuals",
]

#: The 17 reference elements: x_r then u_r (DESIGN.md).
REFERENCE_NAMES: tuple[str, ...] = STATE_NAMES + SECTION_NAMES
_N_FREE = len(FREE_STATE_INDEX)
#: Row labels of `equilibrium_residuals`.
RESIDUAL_NAMES: tuple[str, ...] = tuple(f"d{n}/dt" for n in STATE_NAMES) + (
    "MR_CC", "MR_PI", "MR_GG", "GG balance",
)


class StartMode(enum.Enum):
    """Where the continuation towards a new setpoint starts."""

    WARM = "warm"  # the nearest setpoint solved before (nominal if none is closer)
    COLD = "cold"  # always the nominal point


@dataclass(frozen=True)
class PreprocSettings:
    """Tunables of the preprocessor.

    anchor_sections / section_weights: the least-change rule minimises
    sum w_i (u_i - a_i)^2; defaults a = 1 (nominal), w = 1.
    max_opening_fraction: sections must stay within this fraction of full
    opening (valves.section_max) at a reference; 1.0 = full stroke.
    enforce_limits: refuse an equilibrium that breaks an operational limit
    (speeds, pressures, mixture ratios; lpre_plant.model.limits) by more than
    limit_tolerance (round-off of a setpoint exactly on a bound).
    residual_max: the largest accepted residual norm of the Sec. 3.1 system
    (`equilibrium_residuals`).
    min_continuation_step: the smallest fraction of the setpoint path that the
    continuation may take before it gives up.
    abandon_opening: a continuation gives up once a section passes this multiple
    of its full opening (such a branch does not come back within the strokes).
    cache_size: solved setpoints kept for warm starts and repeated requests.
    """

    envelope: SetpointEnvelope = field(default_factory=default_envelope)
    limits: OperationalLimits = field(default_factory=nominal_limits)
    anchor_sections: tuple[float, ...] = (1.0,) * N_U
    section_weights: tuple[float, ...] = (1.0,) * N_U
    max_opening_fraction: float = 1.0
    enforce_limits: bool = True
    limit_tolerance: float = 1e-9
    residual_max: float = 1e-8
    min_continuation_step: float = 1.0 / 512.0
    abandon_opening: float = 3.0
    cache_size: int = 256
    start: StartMode = StartMode.WARM
    newton: NewtonSettings = field(default_factory=NewtonSettings)

    def __post_init__(self) -> None:
        for name in ("anchor_sections", "section_weights"):
            v = tuple(float(a) for a in getattr(self, name))
            if len(v) != N_U or not all(np.isfinite(v)):
                raise SetpointError(f"{name} must be {N_U} finite numbers, got {v}")
            object.__setattr__(self, name, v)
        if min(self.section_weights) <= 0.0:
            raise SetpointError(f"section_weights must be > 0, got {self.section_weights}")
        if not 0.0 < self.max_opening_fraction <= 1.0:
            raise SetpointError(
                f"max_opening_fraction must be in (0, 1], got {self.max_opening_fraction}"
            )
        if not 0.0 < self.residual_max < 1.0:
            raise SetpointError(f"residual_max must be in (0, 1), got {self.residual_max}")
        if not 0.0 < self.min_continuation_step <= 1.0:
            raise SetpointError("min_continuation_step must be in (0, 1]")
        if not self.abandon_opening > 1.0:
            raise SetpointError(f"abandon_opening must be > 1, got {self.abandon_opening}")
        if self.cache_size < 1:
            raise SetpointError(f"cache_size must be >= 1, got {self.cache_size}")
        if not isinstance(self.start, StartMode):
            raise SetpointError(f"start must be a StartMode, got {self.start!r}")


@dataclass(frozen=True, eq=False)
class Reference:
    """A full-state equilibrium reference of f_c and how it was obtained.

    x_r (12) and u_r (5) are non-dimensional (DESIGN.md order). residual_norm
    is the 2-norm of `equilibrium_residuals` at (x_r, u_r). margins maps each
    operational limit (lpre_plant.model.limits names) to its distance from the
    nearest bound (negative when violated). active_bounds names sections held
    at their upper bound by the least-change rule. iterations counts Newton
    iterations over all continuation steps; solve_time_s is wall time.
    """

    setpoint: Setpoint
    x_r: np.ndarray
    u_r: np.ndarray
    residual_norm: float
    margins: Mapping[str, float]
    iterations: int
    continuation_steps: int
    solve_time_s: float
    warm_start: bool
    active_bounds: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name, size in (("x_r", N_X), ("u_r", N_U)):
            v = np.array(getattr(self, name), dtype=float)
            if v.shape != (size,):
                raise SetpointError(f"{name} must have {size} elements, got shape {v.shape}")
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        object.__setattr__(self, "margins", MappingProxyType(dict(self.margins)))

    def as_vector(self) -> np.ndarray:
        """The 17-element reference (x_r, u_r) of /lpre/reference."""
        return np.concatenate([self.x_r, self.u_r])

    @property
    def min_margin(self) -> tuple[str, float]:
        """The operational limit closest to its bound, and its margin."""
        name = min(self.margins, key=self.margins.__getitem__)
        return name, self.margins[name]


def equilibrium_residuals(model: NLSS, x, u, setpoint: Setpoint) -> np.ndarray:
    """Residuals of the seed paper's Sec. 3.1 system at (x, u), non-dimensional.

    All 12 rows of f_c (dp_CC/dt included, [1/s]), then the mixture ratios of
    the dimensional flows minus the requested ones (MR_CC, MR_PI, MR_GG, plain
    quotients as DESIGN.md defines them), then the GG flow balance
    (in - out) / nominal GG inflow. Zero at an exact solution.
    """
    x = np.asarray(x, dtype=float)
    dx = model.rhs(x, u)
    si = model.scaling.state_to_si(x)
    m_lth, m_vch, m_vco, m_vgh, m_vgo, m_vgc = si[6:12]
    mr_cc, mr_gg, mr_pi = mixture_ratios(si)
    x_nom = model.scaling.x_nominal
    rest = [
        float(mr_cc) - setpoint.mr_cc_r,
        float(mr_pi) - setpoint.mr_pi_r,
        float(mr_gg) - setpoint.mr_gg_r,
        (m_vgh + m_vgo - m_lth - m_vgc) / (x_nom[9] + x_nom[10]),
    ]
    return np.concatenate([dx, rest])


@dataclass(frozen=True, eq=False)
class _Reached:
    """The last point a failed continuation solved: its setpoint and unknowns."""

    setpoint: Setpoint
    z: np.ndarray
    within_stroke: Setpoint | None  # the last point on the way with every section in bounds


@dataclass(frozen=True, eq=False)
class _Solved:
    """A solved point as the cache keeps it: reference and continuation state."""

    reference: Reference
    z: np.ndarray  # unknowns of the least-change solution without bounds
    lam: np.ndarray


class Preprocessor:
    """Setpoint -> equilibrium reference (seed paper Sec. 3.1), with a reference in force.

    `equilibrium(setpoint)` computes (or recalls) the reference of a
    setpoint and raises SetpointError / InfeasibleSetpoint when refused;
    `solve(setpoint)` does the same and on success puts the reference in force
    (`reference`). A refusal leaves the reference in force unchanged. The
    nominal reference is in force from construction.
    """

    def __init__(self, model: NLSS | None = None, settings: PreprocSettings | None = None):
        self.model = build_fc() if model is None else model
        self.settings = PreprocSettings() if settings is None else settings
        self.problem: EquilibriumProblem = build_problem(self.model)
        self._anchor = np.array(self.settings.anchor_sections)
        self._weight = np.array(self.settings.section_weights)
        self._u_hi = section_max() * self.settings.max_opening_fraction
        self._cache: OrderedDict[tuple[float, ...], _Solved] = OrderedDict()
        nominal = self._solve_new(NOMINAL_SETPOINT, StartMode.COLD)
        self._reference = nominal.reference

    # --- public surface ------------------------------------------------------

    @property
    def reference(self) -> Reference:
        """The reference in force: the last one `solve` accepted (nominal at first)."""
        return self._reference

    def solve(self, setpoint) -> Reference:
        """Compute the reference of `setpoint` and put it in force.

        Raises SetpointError (malformed, outside the envelope) or
        InfeasibleSetpoint (no admissible equilibrium); the reference in force
        is then unchanged.
        """
        ref = self.equilibrium(setpoint)
        self._reference = ref
        return ref

    def equilibrium(self, setpoint, start: StartMode | None = None) -> Reference:
        """The reference of `setpoint`, without changing the one in force."""
        sp = parse_setpoint(setpoint, self.settings.envelope)
        key = tuple(sp.as_array().tolist())
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit.reference
        return self._solve_new(sp, self.settings.start if start is None else start).reference

    def open_loop_command(self, setpoint) -> np.ndarray:
        """The open-loop valve sections of `setpoint`: its equilibrium u_r (5, non-dim)."""
        return np.array(self.equilibrium(setpoint).u_r)

    def clear_cache(self) -> None:
        """Forget every solved point except nominal (the next solves start cold)."""
        nominal_key = tuple(NOMINAL_SETPOINT.as_array().tolist())
        keep = self._cache.get(nominal_key)
        self._cache.clear()
        if keep is not None:
            self._cache[nominal_key] = keep

    # --- solving -------------------------------------------------------------

    def _solve_new(self, sp: Setpoint, start: StartMode) -> _Solved:
        t0 = time.perf_counter()
        fixed = fixed_states(sp, self.model)  # may refuse: GG flows not positive
        origins = [self._nominal_origin()]
        if start is StartMode.WARM:
            near = self._nearest(sp)
            if near is not None and near.reference.setpoint != NOMINAL_SETPOINT:
                origins.insert(0, near)
        iterations = steps = 0
        path = None
        reached: list[_Reached] = []
        for origin in origins:
            path, its, n, last = self._continue(origin, sp)
            iterations, steps = iterations + its, steps + n
            if path is not None:
                break
            reached.append(last)
        if path is None:
            raise InfeasibleSetpoint(self._no_equilibrium_reason(sp, reached))
        warm = origin.reference.setpoint != NOMINAL_SETPOINT
        free = path  # the least-change point without bounds: what the cache continues from
        bounded, active, its = self._apply_bounds(sp, fixed, free)
        iterations += its
        z = bounded.z
        x_r = self.problem.state_of(z, fixed)
        u_r = z[_N_FREE:].copy()
        self._check_admissible(sp, x_r, u_r)
        residual = float(np.linalg.norm(equilibrium_residuals(self.model, x_r, u_r, sp)))
        if not residual <= self.settings.residual_max:
            raise InfeasibleSetpoint(
                f"{sp.describe()}: the equilibrium equations keep a residual of {residual:.2g} "
                f"(accepted up to {self.settings.residual_max:g})"
            )
        report = evaluate_limits(x_r, u_r, self.model.scaling, self.settings.limits)
        margins = dict(zip(report.names, report.margin.tolist(), strict=True))
        ref = Reference(
            setpoint=sp,
            x_r=x_r,
            u_r=u_r,
            residual_norm=residual,
            margins=margins,
            iterations=iterations,
            continuation_steps=steps,
            solve_time_s=time.perf_counter() - t0,
            warm_start=warm,
            active_bounds=tuple(SECTION_NAMES[k] for k, _ in active),
        )
        if self.settings.enforce_limits:
            broken = [(n, v) for n, v in report.violated() if v > self.settings.limit_tolerance]
            if broken:
                raise InfeasibleSetpoint(self._limits_reason(sp, report, broken))
        solved = _Solved(reference=ref, z=free.z.copy(), lam=free.lam.copy())
        self._remember(sp, solved)
        return solved

    def _newton(self, fixed, z0, lam0, active=()) -> NewtonResult:
        return solve_kkt(
            self.problem, fixed, z0, lam0, self._anchor, self._weight, active,
            self.settings.newton,
        )

    def _nominal_origin(self) -> _Solved:
        key = tuple(NOMINAL_SETPOINT.as_array().tolist())
        if key in self._cache:
            return self._cache[key]
        # x = 1, u = 1 with zero multipliers solves the nominal KKT system exactly
        # (f_c(1, 1) = 0 by calibration, and u = anchor). The placeholder
        # reference is replaced once the nominal point is solved.
        placeholder = Reference(
            setpoint=NOMINAL_SETPOINT, x_r=np.ones(N_X), u_r=np.ones(N_U), residual_norm=np.inf,
            margins={}, iterations=0, continuation_steps=0, solve_time_s=0.0, warm_start=False,
        )
        return _Solved(reference=placeholder, z=np.ones(N_Z), lam=np.zeros(N_EQ))

    def _nearest(self, sp: Setpoint) -> _Solved | None:
        """The cached point closest to `sp` in setpoint space scaled by the envelope widths."""
        if not self._cache:
            return None
        keys = list(self._cache)
        scaled = (np.array(keys) - sp.as_array()) / self.settings.envelope.widths()
        return self._cache[keys[int(np.argmin(np.einsum("ij,ij->i", scaled, scaled)))]]

    def _continue(self, origin: _Solved, sp: Setpoint):
        """Follow the least-change solution (no bounds) from `origin` to `sp`.

        Straight line in setpoint space; a step that does not converge to a
        physical minimum (all states and sections positive) is halved, a
        successful one doubled. Returns (NewtonResult at sp or None,
        iterations, steps, the last point reached on the way).
        """
        a = origin.reference.setpoint.as_array()
        b = sp.as_array()
        z, lam = origin.z, origin.lam
        s, h = 0.0, 1.0
        iterations = steps = 0
        within = origin.reference.setpoint if self._within_stroke(z) else None
        last = _Reached(origin.reference.setpoint, z, within)
        result: NewtonResult | None = None
        while result is None:
            h = min(h, 1.0 - s)
            target = Setpoint.from_array(b if s + h >= 1.0 else a + (s + h) * (b - a))
            try:
                fixed = fixed_states(target, self.model)
            except InfeasibleSetpoint:
                res = None
            else:
                res = self._newton(fixed, z, lam)
                iterations += res.iterations
                steps += 1
            if res is not None and self._physical(res):
                z, lam = res.z, res.lam
                if self._within_stroke(z):
                    within = target
                last = _Reached(target, z, within)
                if np.max(z[_N_FREE:] / section_max()) > self.settings.abandon_opening:
                    return None, iterations, steps, last
                if s + h >= 1.0:
                    result = res
                s, h = s + h, 2.0 * h
            else:
                h *= 0.5
                if h < self.settings.min_continuation_step:
                    return None, iterations, steps, last
        return result, iterations, steps, last

    def _within_stroke(self, z: np.ndarray) -> bool:
        return bool(np.all(z[_N_FREE:] <= self._u_hi))

    @staticmethod
    def _physical(res: NewtonResult) -> bool:
        return res.converged and res.second_order_ok and bool(np.all(res.z > 0.0))

    def _apply_bounds(self, sp: Setpoint, fixed: np.ndarray, free: NewtonResult):
        """Hold the most over-open section at its bound when the free solution exceeds one.

        One degree of freedom allows one active bound; a second section beyond
        its stroke, or a bound that cannot be held, means no admissible point.
        """
        u = free.z[_N_FREE:]
        over = u / self._u_hi
        if np.all(over <= 1.0):
            return free, (), 0
        k = int(np.argmax(over))
        active = ((k, float(self._u_hi[k])),)
        held = self._newton(fixed, free.z, free.lam, active)
        ok = (
            held.converged and held.second_order_ok and bool(np.all(held.z > 0.0))
            and held.mu[0] >= 0.0
        )
        u_held = held.z[_N_FREE:]
        if ok and np.all(u_held <= self._u_hi * (1.0 + 1e-12)):
            return held, active, held.iterations
        pct = 100.0 * over[k] * self.settings.max_opening_fraction
        detail = ""
        if ok:
            j = int(np.argmax(u_held / self._u_hi))
            detail = (
                f"; holding {SECTION_NAMES[k]} at {self._opening_label()} instead needs "
                f"{SECTION_NAMES[j]} at "
                f"{100.0 * u_held[j] / self._u_hi[j] * self.settings.max_opening_fraction:.0f} %"
            )
        raise InfeasibleSetpoint(
            f"{sp.describe()} needs {SECTION_NAMES[k]} open to {pct:.0f} % of its full section "
            f"(at most {100.0 * self.settings.max_opening_fraction:.0f} % allowed){detail}"
        )

    def _opening_label(self) -> str:
        f = self.settings.max_opening_fraction
        return "full opening" if f == 1.0 else f"{100.0 * f:.0f} % opening"

    def _check_admissible(self, sp: Setpoint, x_r: np.ndarray, u_r: np.ndarray) -> None:
        bad = [f"{n} {v:.3g}" for n, v in zip(STATE_NAMES, x_r, strict=True) if not v > 0.0]
        bad += [f"{n} {v:.3g}" for n, v in zip(SECTION_NAMES, u_r, strict=True) if not v > 0.0]
        if bad:
            raise InfeasibleSetpoint(
                f"{sp.describe()}: the equilibrium is not physical ({', '.join(bad)})"
            )

    def _no_equilibrium_reason(self, sp: Setpoint, reached: list[_Reached]) -> str:
        def distance(r: _Reached) -> float:
            d = (r.setpoint.as_array() - sp.as_array()) / self.settings.envelope.widths()
            return float(np.linalg.norm(d))

        closest = min(reached, key=distance)
        u = closest.z[_N_FREE:]
        k = int(np.argmax(u / self._u_hi))
        reason = f"no equilibrium of the engine model for {sp.describe()}"
        if closest.within_stroke is not None and u[k] > self._u_hi[k]:
            reason += (
                f": on the way to it, {closest.within_stroke.describe()} still has every valve "
                f"within its stroke; beyond, the equilibria need "
                f"{SECTION_NAMES[k]} past full opening ({100.0 * u[k] / section_max()[k]:.0f} % "
                f"at {closest.setpoint.describe()})"
            )
        else:
            reason += f": the equilibria end at {closest.setpoint.describe()}"
        return reason + "; the turbopumps cannot deliver these flows at these mixture ratios"

    def _limits_reason(self, sp: Setpoint, report, broken) -> str:
        parts = []
        names = list(report.names)
        for name, _ in broken:
            k = names.index(name)
            value = float(report.value[k])
            lo, hi = float(report.lower[k]), float(report.upper[k])
            side = f"above {hi:.4g}" if value > hi else f"below {lo:.4g}"
            parts.append(f"{name} {value:.4g} {side}")
        return f"the equilibrium for {sp.describe()} breaks operational limits: " + ", ".join(parts)

    def _remember(self, sp: Setpoint, solved: _Solved) -> None:
        key = tuple(sp.as_array().tolist())
        self._cache[key] = solved
        self._cache.move_to_end(key)
        nominal_key = tuple(NOMINAL_SETPOINT.as_array().tolist())
        while len(self._cache) > self.settings.cache_size:
            oldest = next(iter(self._cache))
            if oldest == nominal_key:
                self._cache.move_to_end(oldest)
                oldest = next(iter(self._cache))
                if oldest == nominal_key:
                    break
            del self._cache[oldest]


def build_preprocessor(
    settings: PreprocSettings | None = None, model: NLSS | None = None
) -> Preprocessor:
    """A ready preprocessor on f_c (nominal engine unless a model is given)."""
    return Preprocessor(model=model, settings=settings)

