"""The equilibrium equations of the preprocessor and their least-change solution.

Seed paper Sec. 3.1: with p_CC and the four valve flows fixed by the setpoint
(`flows.py`), the remaining unknowns are the seven states omega_H, omega_O,
p_GG, p_LTH, p_VGC, mdot_LTH, mdot_VGC and the five sections u; they must
make every ODE of f_c except dp_CC/dt vanish. That is 11 equations in 12
unknowns (the paper's extra GG flow balance is the dp_GG/dt row itself,
RT/V (in - out), so it adds no information): one degree of freedom is left,
physically the split of the GG gas between the two turbines.

The rule that fixes it: the sections change least from an anchor (the
nominal sections u = 1),

    minimise  1/2 sum_i w_i (u_i - a_i)^2   subject to  g(z) = 0,
    and, when a section bound is active, u_k = b_k,

solved as its KKT system with Newton's method and the exact first and second
derivatives of f_c from CasADi. z = (7 free states, 5 sections).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg import lu_factor, lu_solve, null_space

from lpre_plant.model.nlss import NLSS
from lpre_plant.model.scaling import N_U, N_X
from lpre_preproc.flows import FIXED_STATE_INDEX

__all__ = [
    "EQUATION_INDEX",
    "FREE_STATE_INDEX",
    "N_EQ",
    "N_Z",
    "EquilibriumProblem",
    "NewtonResult",
    "NewtonSettings",
    "build_problem",
    "solve_kkt",
]

#: States left to the solver: omega_H, omega_O, p_GG, p_LTH, p_VGC, mdot_LTH, mdot_VGC.
FREE_STATE_INDEX: tuple[int, ...] = (0, 1, 3, 4, 5, 6, 11)
#: Rows of f_c that must vanish: all but dp_CC/dt (row 2).
EQUATION_INDEX: tuple[int, ...] = tuple(i for i in range(N_X) if i != 2)
N_Z = len(FREE_STATE_INDEX) + N_U
N_EQ = len(EQUATION_INDEX)


@dataclass(frozen=True)
class EquilibriumProblem:
    """CasADi functions of the Sec. 3.1 system for one model.

    `derivatives(z, fixed, lam, anchor, weight)` -> (g, dg/dz, grad phi,
    Hessian of the Lagrangian phi + lam' g), all exact.
    """

    model: NLSS
    derivatives: ca.Function
    state: ca.Function

    def state_of(self, z: np.ndarray, fixed: np.ndarray) -> np.ndarray:
        """The 12-element non-dimensional state from the unknowns z and the fixed states."""
        x = np.empty(N_X)
        x[list(FREE_STATE_INDEX)] = z[: len(FREE_STATE_INDEX)]
        x[list(FIXED_STATE_INDEX)] = fixed
        return x

    def evaluate(self, z, fixed, lam, anchor, weight):
        g, jac, grad, hess = self.derivatives(z, fixed, lam, anchor, weight)
        return (
            np.asarray(g).ravel(),
            np.asarray(jac),
            np.asarray(grad).ravel(),
            np.asarray(hess),
        )


def build_problem(model: NLSS) -> EquilibriumProblem:
    """Build the exact-derivative functions of the equilibrium problem of `model`."""
    z = ca.SX.sym("z", N_Z)
    fixed = ca.SX.sym("fixed", len(FIXED_STATE_INDEX))
    lam = ca.SX.sym("lam", N_EQ)
    anchor = ca.SX.sym("anchor", N_U)
    weight = ca.SX.sym("weight", N_U)
    n_free = len(FREE_STATE_INDEX)
    parts: list[ca.SX] = [None] * N_X  # type: ignore[list-item]
    for k, i in enumerate(FREE_STATE_INDEX):
        parts[i] = z[k]
    for k, i in enumerate(FIXED_STATE_INDEX):
        parts[i] = fixed[k]
    x = ca.vertcat(*parts)
    u = z[n_free:]
    g = model.f(x, u)[list(EQUATION_INDEX)]
    phi = 0.5 * ca.sum1(weight * (u - anchor) ** 2)
    lagrangian = phi + ca.dot(lam, g)
    hess = ca.hessian(lagrangian, z)[0]
    derivatives = ca.Function(
        "preproc_kkt",
        [z, fixed, lam, anchor, weight],
        [g, ca.jacobian(g, z), ca.gradient(phi, z), hess],
        ["z", "fixed", "lam", "anchor", "weight"],
        ["g", "jac", "grad", "hess"],
    )
    state = ca.Function("preproc_state", [z, fixed], [x])
    return EquilibriumProblem(model=model, derivatives=derivatives, state=state)


@dataclass(frozen=True)
class NewtonSettings:
    """Stopping and globalisation of the KKT Newton iteration.

    g_tol: max |g| of the f_c rows [1/s, non-dimensional rates]; kkt_tol: max
    |stationarity| of the least-change rule; the step is halved until the
    natural monotonicity test holds, or the iteration fails below min_step.
    """

    max_iterations: int = 30
    g_tol: float = 1e-10
    kkt_tol: float = 1e-9
    min_step: float = 1.0 / 64.0


@dataclass(frozen=True, eq=False)
class NewtonResult:
    """Outcome of one KKT Newton solve at fixed setpoint flows."""

    z: np.ndarray
    lam: np.ndarray
    mu: np.ndarray  # multipliers of the active section bounds
    converged: bool
    iterations: int
    g_max: float  # max |g| (and |u_k - b_k| of held bounds) at z
    kkt_max: float  # max |stationarity| at z
    second_order_ok: bool  # the reduced Hessian is positive definite (a minimum)


def _residual(problem, z, fixed, lam, mu, active, anchor, weight):
    g, jac, grad, hess = problem.evaluate(z, fixed, lam, anchor, weight)
    n_free = len(FREE_STATE_INDEX)
    e = np.zeros((len(active), N_Z))
    b = np.zeros(len(active))
    for row, (k, bound) in enumerate(active):
        e[row, n_free + k] = 1.0
        b[row] = bound
    stat = grad + jac.T @ lam + e.T @ mu
    r = np.concatenate([stat, g, e @ z - b])
    n_a = len(active)
    kkt = np.zeros((N_Z + N_EQ + n_a, N_Z + N_EQ + n_a))
    kkt[:N_Z, :N_Z] = hess
    kkt[:N_Z, N_Z : N_Z + N_EQ] = jac.T
    kkt[N_Z : N_Z + N_EQ, :N_Z] = jac
    kkt[:N_Z, N_Z + N_EQ :] = e.T
    kkt[N_Z + N_EQ :, :N_Z] = e
    return r, kkt, g, stat, jac, hess, e


def _second_order_ok(jac, hess, e) -> bool:
    basis = null_space(np.vstack([jac, e]))
    if basis.shape[1] == 0:
        return True
    reduced = basis.T @ hess @ basis
    return bool(np.min(np.linalg.eigvalsh(0.5 * (reduced + reduced.T))) > 0.0)


def solve_kkt(
    problem: EquilibriumProblem,
    fixed: np.ndarray,
    z0: np.ndarray,
    lam0: np.ndarray,
    anchor: np.ndarray,
    weight: np.ndarray,
    active: tuple[tuple[int, float], ...] = (),
    settings: NewtonSettings | None = None,
) -> NewtonResult:
    """Newton's method on the KKT system of the least-change problem.

    `active` holds (section index, bound) pairs held as equalities. The
    iteration is deterministic: the same inputs give the same iterates.
    """
    s = NewtonSettings() if settings is None else settings
    z, lam, mu = z0.astype(float).copy(), lam0.astype(float).copy(), np.zeros(len(active))
    it = 0
    r, kkt, g, stat, jac, hess, e = _residual(problem, z, fixed, lam, mu, active, anchor, weight)
    while True:
        finite = bool(np.all(np.isfinite(r)))
        # equality rows: f_c rows and held bounds
        g_max = float(np.max(np.abs(r[N_Z:]))) if finite else np.inf
        kkt_max = float(np.max(np.abs(stat))) if finite else np.inf
        done = finite and g_max <= s.g_tol and kkt_max <= s.kkt_tol
        if done or not finite or it >= s.max_iterations:
            return NewtonResult(
                z=z, lam=lam, mu=mu, converged=done, iterations=it, g_max=g_max,
                kkt_max=kkt_max, second_order_ok=done and _second_order_ok(jac, hess, e),
            )
        try:
            lu = lu_factor(kkt, check_finite=True)
        except (ValueError, np.linalg.LinAlgError):
            return NewtonResult(z, lam, mu, False, it, g_max, kkt_max, False)
        step = lu_solve(lu, -r)
        step_norm = float(np.linalg.norm(step))
        if not np.isfinite(step_norm):
            return NewtonResult(z, lam, mu, False, it, g_max, kkt_max, False)
        t = 1.0
        while True:
            zt = z + t * step[:N_Z]
            lt = lam + t * step[N_Z : N_Z + N_EQ]
            mt = mu + t * step[N_Z + N_EQ :]
            trial = _residual(problem, zt, fixed, lt, mt, active, anchor, weight)
            # Natural monotonicity test (Deuflhard): the simplified Newton correction
            # at the trial point, with the current matrix, must shrink. It is
            # invariant to the scaling of the equations, which here spans 1..1e4.
            simplified = lu_solve(lu, -trial[0]) if np.all(np.isfinite(trial[0])) else None
            if simplified is not None:
                ratio = float(np.linalg.norm(simplified)) / max(step_norm, 1e-300)
                if ratio <= 1.0 - 0.25 * t or step_norm < 1e-12:
                    break
            t *= 0.5
            if t < s.min_step:
                return NewtonResult(z, lam, mu, False, it, g_max, kkt_max, False)
        z, lam, mu = zt, lt, mt
        r, kkt, g, stat, jac, hess, e = trial
        it += 1
