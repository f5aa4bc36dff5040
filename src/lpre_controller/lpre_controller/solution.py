"""One MPC solution, and what both solver paths are compared on.

`objective` and `active_set` evaluate a solution on the problem's own data,
whichever path produced it, so that the fast and the reference paths can be
checked against each other (same first move, same cost, same active set).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mpc_problem import MPCProblem
from .settings import N_U

__all__ = ["MPCSolution", "objective", "active_set", "terminal_values"]


@dataclass(frozen=True)
class MPCSolution:
    """Decision variables and report of one solve (deviation variables).

    u: stacked input deviations (Nu*5); slack: state-row slacks (n_slack);
    term_slack: terminal slacks; cost: the solver's objective (min-max cost
    plus slack penalties); path: which path produced it ("daqp",
    "daqp+cuts(n)", "ipopt", "ipopt(fallback)").
    """

    u: np.ndarray
    slack: np.ndarray
    term_slack: np.ndarray
    cost: float
    iterations: int
    success: bool
    accurate: bool
    status_text: str
    path: str
    n_cuts: int = 0

    @property
    def first_move(self) -> np.ndarray:
        return self.u[:N_U]

    @property
    def total_slack(self) -> float:
        return float(np.sum(self.slack) + np.sum(self.term_slack))


def terminal_values(problem: MPCProblem, dx0: np.ndarray, u: np.ndarray) -> np.ndarray:
    """x'Px of every constrained terminal state (n_t,)."""
    x_t = problem.terminal_nominal(dx0, u)[None, :] + problem.term_offsets
    return np.einsum("ij,jk,ik->i", x_t, problem.terminal.p, x_t)


def objective(problem: MPCProblem, dx0: np.ndarray, z0: np.ndarray, u: np.ndarray,
              slack: np.ndarray, term_slack: np.ndarray) -> float:
    """max_i J_i(u) + penalty * slacks, from the condensed data."""
    st = problem.settings
    j0 = 0.5 * u @ problem.hess @ u + problem.nominal_gradient(dx0, z0) @ u
    j0 += problem.nominal_constant(dx0, z0)
    epi = float(np.max(problem.g @ u + problem.scenario_constants(dx0, z0)))
    return float(j0 + epi + st.state_slack_penalty * np.sum(slack)
                 + st.terminal_slack_penalty * np.sum(term_slack))


def active_set(problem: MPCProblem, dx0: np.ndarray, z0: np.ndarray, u_prev: np.ndarray,
               sol: MPCSolution, tol: float = 1e-6) -> frozenset[tuple]:
    """Labels of the constraints active at a solution (residual within `tol`).

    Inputs and rates: absolute tolerance `tol`; state rows (scenario-tightened)
    and slack bounds: `tol`; epigraph rows: scenarios whose cost is within
    tol * max(1, |J|) of the worst; ellipsoids: within tol * alpha_P.
    """
    st = problem.settings
    u = sol.u
    ub = u.reshape(st.n_u, N_U)
    out: set[tuple] = set()
    lo1, hi1 = problem.first_move_bounds(u_prev)
    for k in range(st.n_u):
        lo = lo1 if k == 0 else problem.u_lo_dev
        hi = hi1 if k == 0 else problem.u_hi_dev
        for j in range(N_U):
            if ub[k, j] - lo[j] <= tol:
                out.add(("u_lo", k, j))
            if hi[j] - ub[k, j] <= tol:
                out.add(("u_hi", k, j))
        if k > 0:
            du = ub[k] - ub[k - 1]
            for j in range(N_U):
                if problem.rate_step[j] - du[j] <= tol:
                    out.add(("rate_hi", k, j))
                if du[j] + problem.rate_step[j] <= tol:
                    out.add(("rate_lo", k, j))
    res = problem.a_state @ u - problem.state_rhs(dx0) - sol.slack[problem.slack_of_row]
    for r in np.flatnonzero(res >= -tol):
        out.add(("state", int(r)))
    for r in np.flatnonzero(sol.slack > tol):
        out.add(("slack", int(r)))
    lin_i = problem.g @ u + problem.scenario_constants(dx0, z0)
    j0 = 0.5 * u @ problem.hess @ u + problem.nominal_gradient(dx0, z0) @ u
    scale = tol * max(1.0, abs(float(j0 + np.max(lin_i))))
    for i in np.flatnonzero(lin_i >= np.max(lin_i) - scale):
        out.add(("epigraph", int(i)))
    q = terminal_values(problem, dx0, u)
    alpha = problem.terminal.alpha_p
    lim = alpha + sol.term_slack[problem.slack_of_term]
    for t in np.flatnonzero(q >= lim - tol * max(alpha, 1e-12) * 1e3):
        out.add(("terminal", int(t)))
    for t in np.flatnonzero(sol.term_slack > tol):
        out.add(("terminal_slack", int(t)))
    return frozenset(out)
