"""The PID's pairing evidence: relative gain array and integral controllability.

A decentralised structure of the PID (`baselines/pid.py`) holds one of the five
valves at u_r and pairs each of the four tracked quantities y = (p_CC, MR_CC,
MR_GG, MR_PI) with one of the other four: 5 x 4! = 120 structures. For each,
from the steady-state gain G = C_y (-A_c^{-1} B_c) of the linearised f_s
(`linear.linearise`, `LinearModel.dc_gain`, C_y of `linear.setpoint_rows`)
restricted to its four columns G_p (row i: y_i, column i: its valve):

* the relative gain array (RGA) Lambda = G_p .* (G_p^{-1})^T, whose diagonal
  is the pairing's (1: the loop's gain is the same whether the other loops
  are open or closed; negative: the loop changes sign when they close);
* integral controllability: the eigenvalues of G_p diag(1/g_ii), the
  loops' integrators with a common low gain each scaled by its own
  steady-state gain; every real part positive is needed for that
  decentralised integral loop to be stable at low gain (one in the left half
  plane: unstable for any low gain).

"Closest to one" is measured by the sum over the points and the four
diagonal elements of (ln lambda_ii)^2 (`rga_distance`; symmetric in lambda
and 1/lambda, infinite for a non-positive element), and also given is the
largest |ln lambda_ii| over the points (`worst_log`). Pure numpy on the
linearisation; scripts/pairing.py prints the table docs/controllers.md
quotes.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lpre_controller.baselines.pid import HELD, PAIRING
from lpre_controller.errors import ControllerError
from lpre_controller.linear import TRACKED_NAMES, linearise, setpoint_rows
from lpre_controller.settings import N_U

__all__ = ["VALVES", "Structure", "PointCheck", "StructureCheck", "structures", "in_use",
           "tracked_gain", "relative_gain_array", "ic_eigenvalues", "rga_distance",
           "check_structures", "best"]

#: The valves in the order of the command u (sections A_VCH ... A_VGC).
VALVES = ("VCH", "VCO", "VGH", "VGO", "VGC")


@dataclass(frozen=True)
class Structure:
    """A decentralised structure: the held valve, and the valve of each tracked quantity."""

    held: int
    valves: tuple[int, int, int, int]  # index in u of the valve of p_CC, MR_CC, MR_GG, MR_PI

    def label(self) -> str:
        """E.g. 'VGC held: VGH, VCH, VGO, VCO' (valves of p_CC, MR_CC, MR_GG, MR_PI)."""
        return f"{VALVES[self.held]} held: " + ", ".join(VALVES[j] for j in self.valves)


def structures() -> tuple[Structure, ...]:
    """All 120 structures: each held valve, each pairing of the other four."""
    out: list[Structure] = []
    for held in range(N_U):
        rest = [j for j in range(N_U) if j != held]
        out.extend(Structure(held, (a, b, c, d)) for a, b, c, d in itertools.permutations(rest))
    return tuple(out)


def in_use() -> Structure:
    """The PID's structure (`baselines.pid.PAIRING`, `HELD`)."""
    a, b, c, d = (j for _, j in PAIRING)
    return Structure(HELD, (a, b, c, d))


def tracked_gain(model: Any, x_r: Any, u_r: Any, dt_s: float = 0.01) -> np.ndarray:
    """Steady-state gain (4 x 5) from the sections to y = C_y x at the reference (x_r, u_r)."""
    lin = linearise(model, x_r, u_r, dt_s)
    return setpoint_rows(model.scaling, lin.x_r) @ lin.dc_gain()


def _square(g: Any) -> np.ndarray:
    g = np.asarray(g, dtype=float)
    if g.ndim != 2 or g.shape[0] != g.shape[1]:
        raise ControllerError(f"pairing: expected a square gain matrix, got shape {g.shape}")
    return g


def relative_gain_array(g: Any) -> np.ndarray:
    """Lambda = G .* (G^{-1})^T of a square, invertible steady-state gain G."""
    g = _square(g)
    return g * np.linalg.inv(g).T


def ic_eigenvalues(g: Any) -> np.ndarray:
    """Eigenvalues of G diag(1/g_ii), sorted by real part then imaginary part."""
    g = _square(g)
    d = np.diag(g)
    if np.any(d == 0.0):
        raise ControllerError(f"pairing: a paired channel has no steady-state gain: {d}")
    ev = np.linalg.eigvals(g / d[np.newaxis, :])
    return np.array(sorted(ev.astype(complex), key=lambda v: (round(v.real, 12), v.imag)))


def rga_distance(diagonal: Any) -> float:
    """Sum of (ln lambda_ii)^2; infinite when an element is not positive."""
    d = np.asarray(diagonal, dtype=float)
    return float(np.sum(np.log(d) ** 2)) if np.all(d > 0.0) else float("inf")


@dataclass(frozen=True)
class PointCheck:
    """One structure at one point: its RGA diagonal and eig G_p diag(1/g_ii)."""

    rga_diagonal: np.ndarray
    eigenvalues: np.ndarray

    @property
    def controllable(self) -> bool:
        """Integral-controllable: every eigenvalue in the open right half plane."""
        return bool(np.all(self.eigenvalues.real > 0.0))


@dataclass(frozen=True)
class StructureCheck:
    """One structure at every point."""

    structure: Structure
    points: Mapping[str, PointCheck]

    @property
    def distance(self) -> float:
        """`rga_distance` summed over the points."""
        return float(sum(rga_distance(p.rga_diagonal) for p in self.points.values()))

    @property
    def worst_log(self) -> float:
        """Largest |ln lambda_ii| over the points (infinite for a non-positive element)."""
        d = np.concatenate([p.rga_diagonal for p in self.points.values()])
        return float(np.max(np.abs(np.log(d)))) if np.all(d > 0.0) else float("inf")

    @property
    def controllable(self) -> bool:
        """Integral-controllable at every point."""
        return all(p.controllable for p in self.points.values())


def check_structures(gains: Mapping[str, Any]) -> list[StructureCheck]:
    """Every structure at every point of `gains` (name -> 4 x 5 gain), closest to one first."""
    for name, g in gains.items():
        if np.shape(g) != (len(TRACKED_NAMES), N_U):
            raise ControllerError(f"pairing: gain at {name}: expected shape "
                                  f"({len(TRACKED_NAMES)}, {N_U}), got {np.shape(g)}")
    out = []
    for s in structures():
        pts = {}
        for name, g in gains.items():
            g_p = np.asarray(g, dtype=float)[:, list(s.valves)]
            pts[name] = PointCheck(np.diag(relative_gain_array(g_p)).copy(), ic_eigenvalues(g_p))
        out.append(StructureCheck(s, pts))
    return sorted(out, key=lambda c: (round(c.distance, 9), c.worst_log))


def best(checks: Sequence[StructureCheck], controllable_only: bool = False,
         key: str = "distance") -> StructureCheck:
    """The first structure by `key` ('distance' or 'worst_log', compared to 1e-9, ties
    broken by the other), optionally of the integral-controllable ones only."""
    if key not in ("distance", "worst_log"):
        raise ControllerError(f"pairing: key must be 'distance' or 'worst_log', got {key!r}")
    pool = [c for c in checks if c.controllable or not controllable_only]
    if not pool:
        raise ControllerError("pairing: no structure is integral-controllable at every point")
    other = "worst_log" if key == "distance" else "distance"
    return min(pool, key=lambda c: (round(getattr(c, key), 9), getattr(c, other)))
