"""Operational limits of the engine: the hard constraints of the seed paper.

One place says what may not be exceeded and why; `evaluate_limits` checks a
state and input (or whole trajectories) and says which limits are violated
and by how much. The KPIs (constraint verification time) and the controllers
(state and input constraints, mixture ratios as linear inequalities in the
flows) use this module.

Quantities are non-dimensional by the nominal equilibrium (scaling.py), except
mixture ratios, which are ratios of dimensional flows.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lpre_plant.errors import ModelError
from lpre_plant.model.scaling import N_U, N_X, Scaling, mixture_ratios
from lpre_plant.model.valves import section_max, section_rate_max

__all__ = ["OperationalLimits", "LimitReport", "evaluate_limits", "mixture_ratio_rows",
           "nominal_limits"]

_I_WH, _I_WO, _I_PCC, _I_PGG = 0, 1, 2, 3
_I_VCH, _I_VCO, _I_VGH, _I_VGO = 7, 8, 9, 10


@dataclass(frozen=True)
class OperationalLimits:
    """Bounds with their reasons ([est]: engineering estimates)."""

    # Chamber MR: above 7 the wall heat flux and temperature rise past the
    # cooling design; below 5 combustion efficiency and stability margins drop
    # [est, +-17 % around the seed's 6].
    mr_cc: tuple[float, float] = (5.0, 7.0)
    # GG MR sets the turbine inlet temperature (thermo.gg_temperature): 1.2
    # gives 1160 K, the blade limit taken here; 0.8 (780 K) is the lean limit of
    # stable GG combustion taken here [est].
    mr_gg: tuple[float, float] = (0.8, 1.2)
    # Engine MR: propellant-utilisation band of the stage [est, -14 %/+14 %].
    mr_pi: tuple[float, float] = (4.5, 6.0)
    # Turbopump speeds: 13 % over nominal, the margin to the first critical
    # speed and bearing DN limit taken here [est]; equilibria of the envelope
    # reach 1.10 at p_CC = 1.2 (docs/model.md).
    omega_max: tuple[float, float] = (1.13, 1.13)
    # Pressures: chamber and GG structural limits, 130 bar and 115 bar [est].
    p_cc_max: float = 1.3
    p_gg_max: float = 1.35
    u_min: np.ndarray = field(default_factory=lambda: np.zeros(N_U))
    u_max: np.ndarray = field(default_factory=section_max)
    u_rate_max: np.ndarray = field(default_factory=section_rate_max)

    def __post_init__(self) -> None:
        for name in ("mr_cc", "mr_gg", "mr_pi"):
            lo, hi = getattr(self, name)
            if not 0.0 < lo < hi:
                raise ModelError(f"{name} bounds must satisfy 0 < lo < hi, got {(lo, hi)}")
        for name in ("u_min", "u_max", "u_rate_max"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (N_U,):
                raise ModelError(f"{name} must have {N_U} elements, got shape {v.shape}")
            object.__setattr__(self, name, v)
        if np.any(self.u_min >= self.u_max):
            raise ModelError("u_min must be below u_max")

    def state_upper_bounds(self) -> np.ndarray:
        """Box upper bounds on the non-dimensional state (inf where unbounded)."""
        ub = np.full(N_X, np.inf)
        ub[_I_WH], ub[_I_WO] = self.omega_max
        ub[_I_PCC] = self.p_cc_max
        ub[_I_PGG] = self.p_gg_max
        return ub


def nominal_limits() -> OperationalLimits:
    """A fresh set of the engine's operational limits."""
    return OperationalLimits()


@dataclass(frozen=True)
class LimitReport:
    """Margins and violations of each limit, for one point or a trajectory.

    `violation[..., k] >= 0` is by how much limit `names[k]` is exceeded (0 when
    held), in the limit's own unit (non-dimensional or mixture ratio).
    """

    names: tuple[str, ...]
    value: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    violation: np.ndarray

    @property
    def ok(self):
        """True where every limit holds (per time step for trajectories)."""
        return np.all(self.violation <= 0.0, axis=-1)

    @property
    def margin(self) -> np.ndarray:
        """Distance to the nearest bound of each limit (negative when violated)."""
        return np.minimum(self.value - self.lower, self.upper - self.value)

    def violated(self) -> list[tuple[str, float]]:
        """(name, worst violation) of every limit violated anywhere."""
        worst = np.max(self.violation.reshape(-1, len(self.names)), axis=0)
        return [(n, float(v)) for n, v in zip(self.names, worst, strict=True) if v > 0.0]


def evaluate_limits(
    x,
    u,
    scaling: Scaling,
    limits: OperationalLimits | None = None,
    u_rate=None,
    tol: float = 1e-9,
) -> LimitReport:
    """Check states x (..., 12) and sections u (..., 5) against every limit.

    u_rate (..., 5), the sectional velocities [1/s], is checked when given.
    An excess of at most tol (relative to the bound's size, at least 1) is
    rounding, not a violation: a command that sits exactly on a rate limit
    after a float round trip must not count as breaking it.
    """
    lim = nominal_limits() if limits is None else limits
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.shape[-1] != N_X or u.shape[-1] != N_U:
        raise ModelError(f"expected states (..., {N_X}) and sections (..., {N_U}), got "
                         f"{x.shape} and {u.shape}")
    mr_cc, mr_gg, mr_pi = mixture_ratios(scaling.state_to_si(x))
    cols = [
        ("MR_CC", mr_cc, *lim.mr_cc),
        ("MR_GG", mr_gg, *lim.mr_gg),
        ("MR_PI", mr_pi, *lim.mr_pi),
        ("omega_H", x[..., _I_WH], -np.inf, lim.omega_max[0]),
        ("omega_O", x[..., _I_WO], -np.inf, lim.omega_max[1]),
        ("p_CC", x[..., _I_PCC], -np.inf, lim.p_cc_max),
        ("p_GG", x[..., _I_PGG], -np.inf, lim.p_gg_max),
    ]
    for i, name in enumerate(("A_VCH", "A_VCO", "A_VGH", "A_VGO", "A_VGC")):
        cols.append((name, u[..., i], lim.u_min[i], lim.u_max[i]))
    if u_rate is not None:
        u_rate = np.asarray(u_rate, dtype=float)
        for i, name in enumerate(("VCH", "VCO", "VGH", "VGO", "VGC")):
            cols.append((f"rate_{name}", np.abs(u_rate[..., i]), -np.inf, lim.u_rate_max[i]))
    shape = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    names = tuple(c[0] for c in cols)
    value = np.stack([np.broadcast_to(np.nan_to_num(c[1], nan=np.inf), shape) for c in cols], -1)
    lower = np.broadcast_to(np.array([c[2] for c in cols]), value.shape)
    upper = np.broadcast_to(np.array([c[3] for c in cols]), value.shape)
    excess = np.maximum(lower - value, value - upper)
    scale = np.maximum(1.0, np.where(np.isfinite(upper), np.abs(upper), 0.0))
    violation = np.where(excess > tol * scale, excess, 0.0)
    return LimitReport(names=names, value=value, lower=lower, upper=upper, violation=violation)


def mixture_ratio_rows(scaling: Scaling, limits: OperationalLimits | None = None):
    """Mixture-ratio bounds as linear inequalities G x <= h on the non-dimensional state.

    lo <= m_ox / m_fu <= hi is, for positive flows, m_ox - hi m_fu <= 0 and
    lo m_fu - m_ox <= 0: six rows (MR_CC, MR_GG, MR_PI, each both sides).
    Returns (G (6, 12), h (6,), names).
    """
    lim = nominal_limits() if limits is None else limits
    n = scaling.x_nominal
    rows, names = [], []

    def add(ox: list[int], fu: list[int], lo: float, hi: float, name: str) -> None:
        g_hi = np.zeros(N_X)
        g_lo = np.zeros(N_X)
        for i in ox:
            g_hi[i] += n[i]
            g_lo[i] -= n[i]
        for i in fu:
            g_hi[i] -= hi * n[i]
            g_lo[i] += lo * n[i]
        rows.extend([g_hi, g_lo])
        names.extend([f"{name}_max", f"{name}_min"])

    add([_I_VCO], [_I_VCH], *lim.mr_cc, "MR_CC")
    add([_I_VGO], [_I_VGH], *lim.mr_gg, "MR_GG")
    add([_I_VCO, _I_VGO], [_I_VCH, _I_VGH], *lim.mr_pi, "MR_PI")
    g = np.array(rows)
    # scale each row to unit norm so the rows are comparable in an LP/QP
    g = g / np.linalg.norm(g, axis=1, keepdims=True)
    return g, np.zeros(len(rows)), tuple(names)
