"""Several soft terminal ellipsoids (one per scenario) met by Kelley's cutting planes.

When the condensed QP's solution violates some of the ellipsoids
x_t'P x_t <= alpha_P + sigma_t, the QP is solved again with the tangent
half-spaces of the violated ones at the current prediction added as rows.
Each cut is implied by its ellipsoid, so the feasible set is never enlarged;
the rounds stop when every ellipsoid holds within the tolerance or after
`max_cuts` rounds.
"""

from __future__ import annotations

import daqp
import numpy as np

from lpre_controller.mpc.solution import terminal_values
from lpre_controller.mpc.solvers.condensed_qp import DAQP_EXIT, NO_BOUND, CondensedQP

__all__ = ["cutting_planes", "tangent_cut"]


def tangent_cut(qp: CondensedQP, dx0: np.ndarray, t: int, x_bar: np.ndarray
                ) -> tuple[np.ndarray, float]:
    """Tangent half-space of ellipsoid t at x_bar: 2 x_bar'P x - x_bar'P x_bar <= alpha + s."""
    p = qp.problem
    px = p.terminal.p @ x_bar
    row = np.zeros(qp.nv)
    row[:qp.nu] = 2.0 * px @ p.gamma[-p.lin.a_c.shape[0]:]
    row[qp.i_sigt + p.slack_of_term[t]] = -1.0
    x_free = p.phi[-p.lin.a_c.shape[0]:] @ dx0 + p.term_offsets[t]
    rhs = p.terminal.alpha_p + float(x_bar @ px) - 2.0 * float(px @ x_free)
    return row, rhs


def cutting_planes(qp: CondensedQP, x: np.ndarray, f: np.ndarray, bu: np.ndarray,
                   bl: np.ndarray, dx0: np.ndarray, tol: float
                   ) -> tuple[np.ndarray | None, int, int, str]:
    """Several ellipsoids: Kelley's cutting planes until all hold within `tol`.

    x: the QP's solution without cuts; f, bu, bl: this step's QP vectors.
    Returns (v or None, iterations, rounds, how).
    """
    p = qp.problem
    alpha = p.terminal.alpha_p
    cut_rows: list[np.ndarray] = []
    cut_rhs: list[float] = []
    iters = 0
    for n_cuts in range(1, p.settings.max_cuts + 1):
        u = x[:qp.nu]
        x_t = p.terminal_nominal(dx0, u)[None, :] + p.term_offsets
        q = np.einsum("ij,jk,ik->i", x_t, p.terminal.p, x_t)
        viol = q - alpha - x[qp.i_sigt + p.slack_of_term]
        for t in np.flatnonzero(viol > tol):
            row, rhs = tangent_cut(qp, dx0, int(t), x_t[t])
            cut_rows.append(row)
            cut_rhs.append(rhs)
        n_c = len(cut_rows)
        a_all = np.vstack([qp.a, np.array(cut_rows)])
        bu_all = np.concatenate([bu, np.array(cut_rhs)])
        bl_all = np.concatenate([bl, np.full(n_c, -NO_BOUND)])
        sense = np.zeros(bu_all.size, dtype=np.int32)
        x, _, flag, info = daqp.solve(qp.h, f, a_all, bu_all, bl_all, sense,
                                      **qp.daqp_settings)
        iters += int(info["iterations"])
        if flag not in (1, 2):
            return None, iters, n_cuts, f"DAQP: {DAQP_EXIT.get(int(flag), str(flag))}"
        q = terminal_values(p, dx0, x[:qp.nu])
        if np.all(q - alpha - x[qp.i_sigt + p.slack_of_term] <= tol):
            return x, iters, n_cuts, "cuts"
    return None, iters, p.settings.max_cuts, "cuts exhausted"
