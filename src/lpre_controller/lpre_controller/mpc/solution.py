"""One MPC solution, and what both solver paths are compared on.

`objective` and `active_set` evaluate a solution on the problem's own data,
whichever path produced it, so that the fast and the reference paths can be
checked against each other (same first move, same cost, same active set).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lpre_controller.mpc.offset_free import TargetShift
from lpre_controller.mpc.problem import MPCProblem
from lpre_controller.settings import N_U

__all__ = ["MPCSolution", "objective", "active_set", "constraint_margins", "terminal_values"]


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


def constraint_margins(problem: MPCProblem, dx0: np.ndarray, z0: np.ndarray,
                       u_prev: np.ndarray, sol: MPCSolution,
                       shift: TargetShift | None = None) -> dict[tuple, float]:
    """Distance of every inequality from being active at a solution (0: active).

    Inputs and rates in section units; state rows (scenario-tightened, with
    their slack) in row units; slack bounds by the slack value; epigraph rows
    by the gap of scenario i to the worst, relative to max(1, |J|); terminal
    ellipsoids by alpha_P + slack - x'Px relative to alpha_P. With a target
    shift, dx0 and sol.u are the primed (shifted) quantities the solver saw.
    """
    st = problem.settings
    u = sol.u
    ub = u.reshape(st.n_u, N_U)
    out: dict[tuple, float] = {}
    lo1, hi1 = problem.first_move_bounds(u_prev, shift)
    u_lo, u_hi = problem.input_bounds(shift)
    for k in range(st.n_u):
        lo = lo1 if k == 0 else u_lo
        hi = hi1 if k == 0 else u_hi
        for j in range(N_U):
            out[("u_lo", k, j)] = float(ub[k, j] - lo[j])
            out[("u_hi", k, j)] = float(hi[j] - ub[k, j])
        if k > 0:
            du = ub[k] - ub[k - 1]
            for j in range(N_U):
                out[("rate_hi", k, j)] = float(problem.rate_step[j] - du[j])
                out[("rate_lo", k, j)] = float(du[j] + problem.rate_step[j])
    res = problem.a_state @ u - problem.state_rhs(dx0, shift) \
        - sol.slack[problem.slack_of_row]
    for r, v in enumerate(res):
        out[("state", r)] = float(-v)
    for r, v in enumerate(sol.slack):
        out[("slack", r)] = float(v)
    lin_i = problem.g @ u + problem.scenario_constants(dx0, z0)
    j0 = 0.5 * u @ problem.hess @ u + problem.nominal_gradient(dx0, z0) @ u
    scale = max(1.0, abs(float(j0 + np.max(lin_i))))
    for i, v in enumerate(lin_i):
        out[("epigraph", i)] = float((np.max(lin_i) - v) / scale)
    q = terminal_values(problem, dx0, u)
    alpha = max(problem.terminal.alpha_p, 1e-300)
    lim = problem.terminal.alpha_p + sol.term_slack[problem.slack_of_term]
    for t, v in enumerate(q):
        out[("terminal", t)] = float((lim[t] - v) / alpha)
    for t, v in enumerate(sol.term_slack):
        out[("terminal_slack", t)] = float(v / alpha)
    return out


def active_set(problem: MPCProblem, dx0: np.ndarray, z0: np.ndarray, u_prev: np.ndarray,
               sol: MPCSolution, tol: float = 1e-6, shift: TargetShift | None = None
               ) -> frozenset[tuple]:
    """Labels of the inequalities whose margin (`constraint_margins`) is within `tol`.

    The terminal ellipsoid and its slack count as active within 1e3 tol
    (margins relative to alpha_P, which is ~1e-5).
    """
    marg = constraint_margins(problem, dx0, z0, u_prev, sol, shift)
    return frozenset(k for k, v in marg.items()
                     if v <= (tol * 1e3 if k[0].startswith("terminal") else tol))
