"""How far each model level is from the next (seed paper Sec. 2: 10-25 % in
mass flows and under 10 % in the other states per step of simplification).

Two measures, both as the largest absolute difference in non-dimensional
units (a fraction of the nominal value), split into mass flows and the other
states:

* at equilibrium: for the same valve sections, the equilibrium of the plant
  (held angles, simulated to rest), of f_c and of f_s (Newton on f = 0);
* along the start-up: f_c and f_s simulated from the plant's state at 1.5 s
  with the plant's own section history, against the plant's trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from lpre_plant.errors import EquilibriumError
from lpre_plant.model.nlss import NLSS
from lpre_plant.model.open_loop_run import PLANT_TICK_S
from lpre_plant.model.plant import Plant
from lpre_plant.model.scaling import STATE_NAMES
from lpre_plant.model.valves import angles_from_sections

__all__ = ["LevelGap", "equilibrium_for_sections", "plant_equilibrium", "simulate_nlss",
           "gap", "FLOW_IDX", "OTHER_IDX"]

FLOW_IDX = [i for i, n in enumerate(STATE_NAMES) if n.startswith("mdot")]
OTHER_IDX = [i for i, n in enumerate(STATE_NAMES) if not n.startswith("mdot")]


@dataclass(frozen=True)
class LevelGap:
    """Largest |difference| in flows and in the other states (fractions of nominal)."""

    flows: float
    others: float
    worst_state: str

    def as_percent(self) -> tuple[float, float]:
        return 100.0 * self.flows, 100.0 * self.others


def gap(a: np.ndarray, b: np.ndarray) -> LevelGap:
    d = np.abs(np.asarray(a) - np.asarray(b)).reshape(-1, len(STATE_NAMES))
    worst = np.max(d, axis=0)
    return LevelGap(flows=float(worst[FLOW_IDX].max()), others=float(worst[OTHER_IDX].max()),
                    worst_state=STATE_NAMES[int(np.argmax(worst))])


def equilibrium_for_sections(model: NLSS, u, x0=None, tol: float = 1e-11) -> np.ndarray:
    """x with f(x, u) = 0 by Newton's method with the exact Jacobian."""
    x = np.ones(len(STATE_NAMES)) if x0 is None else np.array(x0, dtype=float)
    u = np.asarray(u, dtype=float)
    for _ in range(60):
        f = model.rhs(x, u)
        if np.max(np.abs(f)) < tol:
            return x
        a, _ = model.jacobians(x, u)
        step = np.linalg.solve(a, -f)
        lam = 1.0
        while lam > 1e-4:  # backtracking on |f|
            xn = x + lam * step
            if np.all(np.isfinite(model.rhs(xn, u))) and (
                    np.max(np.abs(model.rhs(xn, u))) < np.max(np.abs(f))):
                break
            lam *= 0.5
        x = x + lam * step
    raise EquilibriumError(f"{model.name}: no equilibrium found for sections {u}")


def plant_equilibrium(plant: Plant, u, hold_s: float = 5.0) -> np.ndarray:
    """Measured state after holding the angles of sections u for hold_s (from plant.state)."""
    alpha = angles_from_sections(u)
    for _ in range(int(round(hold_s / PLANT_TICK_S))):
        plant.step(alpha, PLANT_TICK_S)
    return plant.measured_state()


def simulate_nlss(model: NLSS, x0, t: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    """States of model at the times t[k] = t0 + (k+1) dt, inputs u[k] held over each step."""
    x = ca.MX.sym("x", len(STATE_NAMES))
    p = ca.MX.sym("u", u.shape[1])
    f = ca.integrator("nlss_step", "cvodes", {"x": x, "p": p, "ode": model.f(x, p)}, 0.0, dt,
                      {"abstol": 1e-10, "reltol": 1e-8})
    out = np.empty((len(t), len(STATE_NAMES)))
    xk = np.asarray(x0, dtype=float)
    for k in range(len(t)):
        xk = np.asarray(f(x0=xk, p=u[k])["xf"]).ravel()
        out[k] = xk
    return out
