"""The exact condensed QP of one `MPCProblem` as DAQP takes it: layout and constant data.

Decision vector v = (U, s, sigma, sigma_T): the stacked input deviations, the
epigraph variable of the scenario max, the state-row slacks and the terminal
slacks. The QP (see `problem.py` for why it is exact):

    min 0.5 U'HU + f_0'U + s + rho 1'sigma + rho_T 1'sigma_T
    s.t. g_i'U - s <= -c_i                      (epigraph, every scenario)
         A_state U - E sigma <= b_tight - N x_0  (soft, scenario-tightened)
         |u_{k+1} - u_k| <= rate dt              (sectional velocity)
         section bounds, first move within u_prev +- rate dt (hard)
         sigma, sigma_T >= 0.

`condense` builds what does not change from step to step: the index layout
of v, the Hessian, the linear part of the gradient, the constraint rows
(horizon rates, epigraph, state rows), the unshifted bounds on [v; rows],
DAQP's settings, and DAQP's exit flags (`DAQP_EXIT`). The terminal
ellipsoids x_t'P x_t <= alpha_P + sigma_T are not rows of this QP (see
`single_ellipsoid.py` and `cutting_planes.py`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lpre_controller.mpc.problem import MPCProblem
from lpre_controller.settings import N_U

__all__ = ["CondensedQP", "condense", "DAQP_EXIT", "NO_BOUND"]

# exit flags of DAQP (daqp.solve docstring and its documentation)
DAQP_EXIT = {
    1: "optimal",
    2: "soft optimal",
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "nonconvex",
    -6: "initial active set overdetermined",
    -7: "time limit",
}
NO_BOUND = 1e30  # a bound DAQP treats as absent


@dataclass(frozen=True)
class CondensedQP:
    """Constant data of the condensed QP of `problem` (decision vector v, constraints [v; rows]).

    nu, i_s, i_sig, i_sigt, nv: length of U, index of s, first index of sigma
    and of sigma_T, length of v. h, f_const: Hessian and constant gradient.
    a: the rows (rates, epigraph, state rows: `rows_rate`, `rows_epi`,
    `rows_state`, `n_rows` in all). bu, bl, sense: bounds of [v; rows] before
    the step's vectors are set. full: [I; a], the values of every constraint.
    daqp_settings: the DAQP settings every solve uses.
    """

    problem: MPCProblem
    nu: int
    i_s: int
    i_sig: int
    i_sigt: int
    nv: int
    h: np.ndarray
    f_const: np.ndarray
    a: np.ndarray
    rows_rate: slice
    rows_epi: slice
    rows_state: slice
    n_rows: int
    bu: np.ndarray
    bl: np.ndarray
    sense: np.ndarray
    full: np.ndarray
    daqp_settings: dict[str, Any]


def condense(problem: MPCProblem) -> CondensedQP:
    """The layout, rows and unshifted bounds of the condensed QP of problem."""
    st = problem.settings
    nu = problem.n_u_dec
    i_s = nu
    i_sig = nu + 1
    i_sigt = nu + 1 + problem.n_slack
    nv = i_sigt + problem.n_term_slack
    h = np.zeros((nv, nv))
    h[:nu, :nu] = problem.hess
    f = np.zeros(nv)
    f[i_s] = 1.0
    f[i_sig:i_sigt] = st.state_slack_penalty
    f[i_sigt:] = st.terminal_slack_penalty

    blocks = []
    lo_parts = []
    hi_parts = []
    # horizon rate rows
    n_rate = (st.n_u - 1) * N_U
    a_rate = np.zeros((n_rate, nv))
    for k in range(1, st.n_u):
        for j in range(N_U):
            r = (k - 1) * N_U + j
            a_rate[r, k * N_U + j] = 1.0
            a_rate[r, (k - 1) * N_U + j] = -1.0
    blocks.append(a_rate)
    lo_parts.append(-np.tile(problem.rate_step, st.n_u - 1))
    hi_parts.append(np.tile(problem.rate_step, st.n_u - 1))
    # epigraph rows
    n_s = problem.g.shape[0]
    a_epi = np.zeros((n_s, nv))
    a_epi[:, :nu] = problem.g
    a_epi[:, i_s] = -1.0
    blocks.append(a_epi)
    # state rows
    n_st = problem.a_state.shape[0]
    a_st = np.zeros((n_st, nv))
    a_st[:, :nu] = problem.a_state
    a_st[np.arange(n_st), i_sig + problem.slack_of_row] = -1.0
    blocks.append(a_st)
    a = np.ascontiguousarray(np.vstack(blocks))
    rows_rate = slice(0, n_rate)
    rows_epi = slice(n_rate, n_rate + n_s)
    rows_state = slice(n_rate + n_s, n_rate + n_s + n_st)
    n_rows = a.shape[0]

    bu = np.full(nv + n_rows, NO_BOUND)
    bl = np.full(nv + n_rows, -NO_BOUND)
    # simple bounds: inputs (first block set per step), slacks >= 0
    bl[nu:nv] = -NO_BOUND
    bl[i_sig:nv] = 0.0
    u_hi = np.tile(problem.u_hi_dev, st.n_u)
    u_lo = np.tile(problem.u_lo_dev, st.n_u)
    bu[:nu] = u_hi
    bl[:nu] = u_lo
    off = nv
    bl[off + rows_rate.start:off + rows_rate.stop] = lo_parts[0]
    bu[off + rows_rate.start:off + rows_rate.stop] = hi_parts[0]
    sense = np.zeros(nv + n_rows, dtype=np.int32)
    return CondensedQP(
        problem=problem, nu=nu, i_s=i_s, i_sig=i_sig, i_sigt=i_sigt, nv=nv, h=h,
        f_const=f, a=a, rows_rate=rows_rate, rows_epi=rows_epi, rows_state=rows_state,
        n_rows=n_rows, bu=bu, bl=bl, sense=sense,
        full=np.vstack([np.eye(nv), a]),  # simple bounds, then rows
        daqp_settings={"primal_tol": st.daqp_primal_tol, "iter_limit": 5000},
    )
