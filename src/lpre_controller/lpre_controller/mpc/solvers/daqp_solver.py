"""Fast MPC path: the exact condensed QP solved with DAQP, the terminal ellipsoid exactly.

`FastSolver` holds the DAQP workspaces of one `MPCProblem`'s condensed QP
(`condensed_qp.py`), sets this step's vectors (gradient, scenario constants,
state-row bounds, first-move and shifted section bounds) and solves the QP
without the terminal constraints x_t'P x_t <= alpha_P + sigma_T, which are
quadratic and never linearised blindly: the ellipsoids are checked (to
`ellipsoid_tol * alpha_P`). Only if one is violated:
* one ellipsoid (terminal set on the nominal prediction, the default): its
  KKT multiplier mu in [0, rho_T] is found exactly (`single_ellipsoid.py`),
  by equality-constrained solves on the QP's active set with a KKT check,
  and QPs at trial values of mu (`FastSolver._qp_with_penalty`, with the
  presolve of `FastSolver._needed_rows`) where that check fails;
* several ellipsoids (one per scenario): Kelley's cutting planes, tangent
  half-spaces of the violated ellipsoids (each implied by its ellipsoid, so
  the feasible set is never enlarged), up to `max_cuts` rounds
  (`cutting_planes.py`).
When DAQP fails or these do not converge, `success` is False and the caller
falls back to the IPOPT path.
"""

from __future__ import annotations

import daqp
import numpy as np

from lpre_controller.mpc.offset_free import TargetShift
from lpre_controller.mpc.problem import MPCProblem
from lpre_controller.mpc.solution import MPCSolution, terminal_values
from lpre_controller.mpc.solvers.condensed_qp import DAQP_EXIT, condense
from lpre_controller.mpc.solvers.cutting_planes import cutting_planes
from lpre_controller.mpc.solvers.single_ellipsoid import SingleEllipsoid
from lpre_controller.settings import N_U

__all__ = ["FastSolver"]


class FastSolver:
    """Condensed QP of one `MPCProblem` with a reusable DAQP workspace."""

    def __init__(self, problem: MPCProblem) -> None:
        self.problem = problem
        st = problem.settings
        qp = condense(problem)
        self._qp = qp
        nu, nv = qp.nu, qp.nv
        self._model = daqp.Model()
        self._model.setup(qp.h, qp.f_const.copy(), qp.a, qp.bu.copy(),
                          qp.bl.copy(), qp.sense.copy())
        for key, val in qp.daqp_settings.items():
            self._model.settings[key] = val
        # (x_0, z_0) -> (gradient of J_0, scenario constants c_i, state-row bounds)
        n_z = problem.f_z.shape[1]
        n_x = problem.f_x.shape[1]
        self._step_map = np.vstack([
            np.hstack([problem.f_x, problem.f_z]),
            np.hstack([problem.c_x, problem.c_zz]),
            np.hstack([-problem.n_state, np.zeros((problem.n_state.shape[0], n_z))]),
        ])
        self._step_off = np.concatenate([np.zeros(nu), problem.c_c, problem.b_state])
        self._n_epi_end = nu + problem.c_c.size
        self._xz = np.zeros(n_x + n_z)
        self._c_scen = np.zeros(problem.c_c.size)
        self._first_bounds = (np.zeros(N_U), np.zeros(N_U))
        self._keep: np.ndarray | None = None  # constraints fresh QPs carry (`_needed_rows`)
        self._presolve_data: tuple[np.ndarray, ...] = (np.zeros(0), np.zeros(N_U),
                                                       problem.u_lo_dev, problem.u_hi_dev)
        # One ellipsoid: its multiplier search, and a second workspace for it with
        # positive slack: the penalty rho_T (q - alpha) is a fixed quadratic, so its
        # Hessian is set once.
        self._ellipsoid: SingleEllipsoid | None = None
        self._model_slack: daqp.Model | None = None
        if problem.term_offsets.shape[0] == 1:
            self._ellipsoid = SingleEllipsoid(qp)
            n = problem.lin.a_c.shape[0]
            g_t = problem.gamma[-n:]
            self._hess_term = g_t.T @ problem.terminal.p @ g_t
            h_rho = qp.h.copy()
            h_rho[:nu, :nu] += 2.0 * st.terminal_slack_penalty * self._hess_term
            self._h_rho = h_rho
            self._model_slack = daqp.Model()
            bu_rho = qp.bu.copy()
            bu_rho[qp.i_sigt:nv] = 0.0
            self._model_slack.setup(h_rho, qp.f_const.copy(), qp.a, bu_rho,
                                    qp.bl.copy(), qp.sense.copy())
            for key, val in qp.daqp_settings.items():
                self._model_slack.settings[key] = val

    def _vectors(self, dx0: np.ndarray, z0: np.ndarray, u_prev: np.ndarray,
                 shift: TargetShift | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """QP vectors of this step: gradient f, upper and lower bounds.

        One product with the stacked map of (x_0, z_0) gives the gradient of
        J_0, the scenario constants c_i and the state-row right-hand sides.
        A target shift (offset-free correction) moves the section bounds of
        every input block by -du_s and the state rows by -C_rows dx_s; the
        precomputed bounds of __init__ are the unshifted ones.
        """
        qp = self._qp
        p = self.problem
        nv, nu = qp.nv, qp.nu
        xz = np.concatenate([dx0, z0])
        vec = self._step_map @ xz + self._step_off
        self._xz = xz
        f = qp.f_const.copy()
        f[:nu] = vec[:nu]
        self._c_scen = vec[nu:self._n_epi_end]
        rhs = vec[self._n_epi_end:]
        bu = qp.bu.copy()
        bl = qp.bl.copy()
        u_lo, u_hi = p.input_bounds(shift)
        u_dev = u_prev - p.lin.u_r
        if shift is not None:
            rhs = rhs + p.row_shift(shift)
            bu[:nu] = np.tile(u_hi, p.settings.n_u)
            bl[:nu] = np.tile(u_lo, p.settings.n_u)
            u_dev = u_dev - shift.du_s
        lo1, hi1 = p.first_move_bounds(u_prev, shift)
        self._first_bounds = (lo1, hi1)
        bl[:N_U] = lo1
        bu[:N_U] = hi1
        bu[nv + qp.rows_epi.start:nv + qp.rows_epi.stop] = -self._c_scen
        bu[nv + qp.rows_state.start:nv + qp.rows_state.stop] = rhs
        self._keep = None  # computed on first use by a fresh QP of this step
        self._presolve_data = (rhs, u_dev, u_lo, u_hi)
        return f, bu, bl

    def _needed_rows(self, rhs: np.ndarray, u_prev_dev: np.ndarray, u_lo: np.ndarray,
                     u_hi: np.ndarray) -> np.ndarray:
        """Indices into [bounds; rows] of the constraints a fresh QP must carry.

        Exact presolve: u_k can only lie in the box u_prev +- k rate dt cut by
        the section bounds (first-move and horizon rate limits), so a state row
        whose largest value over that box is below its bound (with margin) can
        never be active, with or without its slack (>= 0), and is left out of
        the QPs that are set up afresh within the step. The multipliers of
        those QPs are mapped back to the full index set. u_prev_dev, u_lo and
        u_hi are in the solver's (possibly shifted) input coordinates.
        """
        qp = self._qp
        p = self.problem
        n_u = p.settings.n_u
        steps = np.arange(1, n_u + 1)[:, None] * p.rate_step[None, :]
        lo = np.maximum(u_lo[None, :], u_prev_dev[None, :] - steps).ravel()
        hi = np.minimum(u_hi[None, :], u_prev_dev[None, :] + steps).ravel()
        a = p.a_state
        worst = np.maximum(a * lo, a * hi).sum(axis=1)
        needed = worst > rhs - 1e-9 * np.maximum(1.0, np.abs(rhs))
        nv = qp.nv
        state_idx = nv + qp.rows_state.start + np.flatnonzero(needed)
        return np.concatenate([np.arange(nv + qp.rows_state.start), state_idx])

    def _qp_with_penalty(self, f: np.ndarray, bu: np.ndarray, bl: np.ndarray,
                         dx0: np.ndarray, mu: float
                         ) -> tuple[np.ndarray, np.ndarray, int, int]:
        """min F(v) + mu (x_T'P x_T - alpha) over the linear rows, sigma_T fixed at 0.

        x_T is the single constrained terminal state (n_t = 1); returns
        (v, multipliers, flag, iterations).
        """
        qp = self._qp
        p = self.problem
        n = p.lin.a_c.shape[0]
        g_t = p.gamma[-n:]
        x_free = p.phi[-n:] @ dx0 + p.term_offsets[0]
        f_mu = f.copy()
        f_mu[:qp.nu] += 2.0 * mu * (g_t.T @ (p.terminal.p @ x_free))
        bu_mu = bu.copy()
        bu_mu[qp.i_sigt:qp.nv] = 0.0
        if mu == p.settings.terminal_slack_penalty and self._model_slack is not None:
            self._model_slack.update(f=f_mu, bupper=bu_mu, blower=bl)
            x, _, flag, info = self._model_slack.solve()
        else:
            h = qp.h.copy()
            h[:qp.nu, :qp.nu] += 2.0 * mu * self._hess_term
            if self._keep is None:
                self._keep = self._needed_rows(*self._presolve_data)
            keep = self._keep
            rows = keep[keep >= qp.nv] - qp.nv
            x, _, flag, info = daqp.solve(h, f_mu, qp.a[rows], bu_mu[keep], bl[keep],
                                          qp.sense[keep], **qp.daqp_settings)
            lam = np.zeros(qp.nv + qp.n_rows)
            lam[keep] = np.asarray(info["lam"])
            return x, lam, int(flag), int(info["iterations"])
        return x, np.asarray(info["lam"]), int(flag), int(info["iterations"])

    def solve(self, dx0: np.ndarray, z0: np.ndarray, u_prev: np.ndarray,
              shift: TargetShift | None = None) -> MPCSolution:
        """Solve at measured deviation dx0, integral state z0 and previous command u_prev.

        With a target shift (dx_s, du_s) dx0 is the deviation from the target,
        dx - dx_s, and the returned inputs are du - du_s (offset-free
        correction); None is the plain problem.

        Path "daqp": one QP, ellipsoids inactive. "daqp+slack": one ellipsoid
        with positive slack (two QPs). "daqp+mu(n)": one ellipsoid met exactly
        by the multiplier search (n QPs). "daqp+cuts(n)": several ellipsoids,
        n cutting-plane rounds. `success` is False (the caller then falls back
        to IPOPT) when DAQP fails or the exact step does not converge.
        """
        qp = self._qp
        p = self.problem
        st = p.settings
        f, bu, bl = self._vectors(dx0, z0, u_prev, shift)
        self._model.update(f=f, bupper=bu, blower=bl)
        x, _, flag, info = self._model.solve()
        iters = int(info["iterations"])
        if flag not in (1, 2):
            return self._failed(int(flag), iters)
        lam = np.asarray(info["lam"])
        alpha = p.terminal.alpha_p
        tol = st.ellipsoid_tol * max(alpha, 1e-12)
        q = terminal_values(p, dx0, x[:qp.nu])
        path = "daqp"
        n_cuts = 0
        if np.any(q - alpha - x[qp.i_sigt + p.slack_of_term] > tol):
            if self._ellipsoid is not None:  # one ellipsoid (n_t = 1)
                x_new, it, n_qp, how = self._ellipsoid.solve(f, bu, bl, dx0, x, lam, tol,
                                                             self._qp_with_penalty)
                path = "daqp+slack" if how == "slack" else f"daqp+mu({n_qp})"
            else:
                x_new, it, n_cuts, how = cutting_planes(qp, x, f, bu, bl, dx0, tol)
                path = f"daqp+cuts({n_cuts})"
            iters += it
            if x_new is None:
                return MPCSolution(u=x[:qp.nu].copy(), slack=np.zeros(p.n_slack),
                                   term_slack=np.zeros(p.n_term_slack), cost=float("nan"),
                                   iterations=iters, success=False, accurate=False,
                                   status_text=how, path=path, n_cuts=n_cuts)
            x = x_new
            flag = 1
        u = x[:qp.nu].copy()
        lo1, hi1 = self._first_bounds
        u[:N_U] = np.clip(u[:N_U], lo1, hi1)
        slack = np.maximum(x[qp.i_sig:qp.i_sigt], 0.0)
        if path != "daqp":
            q = terminal_values(p, dx0, u)
        term_slack = np.zeros(p.n_term_slack)
        np.maximum.at(term_slack, p.slack_of_term, q - alpha)
        # DAQP's fval is that of its proximal iterations when H is singular (the
        # epigraph and slack variables enter linearly): evaluate the objective,
        # max_i J_i + penalties (as `solution.objective`, from this step's vectors).
        xz = self._xz
        cost = float(0.5 * u @ p.hess @ u + f[:qp.nu] @ u + xz @ p.j0_form @ xz
                     + np.max(p.g @ u + self._c_scen)
                     + st.state_slack_penalty * np.sum(slack)
                     + st.terminal_slack_penalty * np.sum(term_slack))
        return MPCSolution(u=u, slack=slack, term_slack=term_slack, cost=cost,
                           iterations=iters, success=True, accurate=flag == 1,
                           status_text=DAQP_EXIT.get(int(flag), str(flag)), path=path,
                           n_cuts=n_cuts)

    def _failed(self, flag: int, iters: int, n_cuts: int = 0) -> MPCSolution:
        p = self.problem
        text = DAQP_EXIT.get(int(flag), f"exit flag {flag}")
        return MPCSolution(u=np.zeros(p.n_u_dec), slack=np.zeros(p.n_slack),
                           term_slack=np.zeros(p.n_term_slack), cost=float("nan"),
                           iterations=iters, success=False, accurate=False,
                           status_text=f"DAQP: {text}", path="daqp", n_cuts=n_cuts)
