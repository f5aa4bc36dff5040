"""Fast MPC path: the exact condensed QP solved with DAQP, the terminal ellipsoid exactly.

Decision vector v = (U, s, sigma, sigma_T): the stacked input deviations, the
epigraph variable of the scenario max, the state-row slacks and the terminal
slacks. The QP (see `mpc_problem.py` for why it is exact):

    min 0.5 U'HU + f_0'U + s + rho 1'sigma + rho_T 1'sigma_T
    s.t. g_i'U - s <= -c_i                      (epigraph, every scenario)
         A_state U - E sigma <= b_tight - N x_0  (soft, scenario-tightened)
         |u_{k+1} - u_k| <= rate dt              (sectional velocity)
         section bounds, first move within u_prev +- rate dt (hard)
         sigma, sigma_T >= 0.

The terminal constraints x_t'P x_t <= alpha_P + sigma_T are quadratic and are
never linearised blindly: the QP is solved without them and the ellipsoids
are checked (to `ellipsoid_tol * alpha_P`). Only if one is violated:
* one ellipsoid (terminal set on the nominal prediction, the default): its
  KKT multiplier mu in [0, rho_T] is found exactly (`_single_ellipsoid`), by
  equality-constrained solves on the QP's active set with a KKT check, and
  QPs at trial values of mu where that check fails;
* several ellipsoids (one per scenario): Kelley's cutting planes, tangent
  half-spaces of the violated ellipsoids (each implied by its ellipsoid, so
  the feasible set is never enlarged), up to `max_cuts` rounds.
When DAQP fails or these do not converge, `success` is False and the caller
falls back to the IPOPT path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import daqp
import numpy as np
import scipy.linalg

from lpre_controller.mpc.offset_free import TargetShift
from lpre_controller.mpc.problem import MPCProblem
from lpre_controller.mpc.solution import MPCSolution, terminal_values
from lpre_controller.settings import N_U

__all__ = ["FastSolver", "DAQP_EXIT"]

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
_INF = 1e30


@dataclass(frozen=True)
class _Factors:
    """Active-set data of the multiplier step (see `FastSolver._factors`)."""

    var_act: np.ndarray  # variables at an active bound
    var_side: np.ndarray  # +1 upper, -1 lower
    row_act: np.ndarray  # active rows
    row_side: np.ndarray
    free: np.ndarray  # the other variables (sigma_T excluded: fixed at 0)
    a_g: np.ndarray  # active rows (all variables)
    a_gf: np.ndarray  # active rows on the free variables
    pinv: np.ndarray  # pinv(a_gf) (free x rows): particular solutions, multipliers
    z: np.ndarray  # null space of a_gf (free x d)
    chol: np.ndarray  # lower Cholesky factor of Z'H_ff Z
    u_n: np.ndarray  # thin SVD of N = M_r C^{-T}
    sig: np.ndarray
    vt_n: np.ndarray
    s2: np.ndarray  # 2 sig^2


class FastSolver:
    """Condensed QP of one `MPCProblem` with a reusable DAQP workspace."""

    def __init__(self, problem: MPCProblem) -> None:
        self.problem = problem
        st = problem.settings
        nu = problem.n_u_dec
        self._nu = nu
        self._i_s = nu
        self._i_sig = nu + 1
        self._i_sigt = nu + 1 + problem.n_slack
        nv = self._i_sigt + problem.n_term_slack
        self._nv = nv
        h = np.zeros((nv, nv))
        h[:nu, :nu] = problem.hess
        self._h = h
        f = np.zeros(nv)
        f[self._i_s] = 1.0
        f[self._i_sig:self._i_sigt] = st.state_slack_penalty
        f[self._i_sigt:] = st.terminal_slack_penalty
        self._f_const = f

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
        a_epi[:, self._i_s] = -1.0
        blocks.append(a_epi)
        # state rows
        n_st = problem.a_state.shape[0]
        a_st = np.zeros((n_st, nv))
        a_st[:, :nu] = problem.a_state
        a_st[np.arange(n_st), self._i_sig + problem.slack_of_row] = -1.0
        blocks.append(a_st)
        self._a = np.ascontiguousarray(np.vstack(blocks))
        self._rows_rate = slice(0, n_rate)
        self._rows_epi = slice(n_rate, n_rate + n_s)
        self._rows_state = slice(n_rate + n_s, n_rate + n_s + n_st)
        n_rows = self._a.shape[0]
        self._n_rows = n_rows

        self._bu = np.full(nv + n_rows, _INF)
        self._bl = np.full(nv + n_rows, -_INF)
        # simple bounds: inputs (first block set per step), slacks >= 0
        self._bl[nu:nv] = -_INF
        self._bl[self._i_sig:nv] = 0.0
        u_hi = np.tile(problem.u_hi_dev, st.n_u)
        u_lo = np.tile(problem.u_lo_dev, st.n_u)
        self._bu[:nu] = u_hi
        self._bl[:nu] = u_lo
        off = nv
        self._bl[off + self._rows_rate.start:off + self._rows_rate.stop] = lo_parts[0]
        self._bu[off + self._rows_rate.start:off + self._rows_rate.stop] = hi_parts[0]
        self._sense = np.zeros(nv + n_rows, dtype=np.int32)
        self._settings = {"primal_tol": st.daqp_primal_tol, "iter_limit": 5000}
        self._model = daqp.Model()
        self._model.setup(self._h, self._f_const.copy(), self._a, self._bu.copy(),
                          self._bl.copy(), self._sense.copy())
        for key, val in self._settings.items():
            self._model.settings[key] = val
        self._full = np.vstack([np.eye(nv), self._a])  # simple bounds, then rows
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
        self._warm_lam: np.ndarray | None = None  # active set of the last multiplier step
        self._warm_mu: float | None = None  # and its multiplier
        self._factor_cache: dict[bytes, _Factors | None] = {}
        # Second workspace for a single soft ellipsoid with positive slack: the
        # penalty rho_T (q - alpha) is a fixed quadratic, so its Hessian is set once.
        self._model_slack: daqp.Model | None = None
        if problem.term_offsets.shape[0] == 1:
            n = problem.lin.a_c.shape[0]
            g_t = problem.gamma[-n:]
            self._hess_term = g_t.T @ problem.terminal.p @ g_t
            l_p = np.linalg.cholesky(problem.terminal.p)  # P = L L'
            self._l_t = l_p.T
            self._m_full = np.zeros((n, nv))
            self._m_full[:, :nu] = l_p.T @ g_t
            h_rho = self._h.copy()
            h_rho[:nu, :nu] += 2.0 * st.terminal_slack_penalty * self._hess_term
            self._h_rho = h_rho
            self._model_slack = daqp.Model()
            bu_rho = self._bu.copy()
            bu_rho[self._i_sigt:nv] = 0.0
            self._model_slack.setup(h_rho, self._f_const.copy(), self._a, bu_rho,
                                    self._bl.copy(), self._sense.copy())
            for key, val in self._settings.items():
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
        p = self.problem
        nv, nu = self._nv, self._nu
        xz = np.concatenate([dx0, z0])
        vec = self._step_map @ xz + self._step_off
        self._xz = xz
        f = self._f_const.copy()
        f[:nu] = vec[:nu]
        self._c_scen = vec[nu:self._n_epi_end]
        rhs = vec[self._n_epi_end:]
        bu = self._bu.copy()
        bl = self._bl.copy()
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
        bu[nv + self._rows_epi.start:nv + self._rows_epi.stop] = -self._c_scen
        bu[nv + self._rows_state.start:nv + self._rows_state.stop] = rhs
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
        p = self.problem
        n_u = p.settings.n_u
        steps = np.arange(1, n_u + 1)[:, None] * p.rate_step[None, :]
        lo = np.maximum(u_lo[None, :], u_prev_dev[None, :] - steps).ravel()
        hi = np.minimum(u_hi[None, :], u_prev_dev[None, :] + steps).ravel()
        a = p.a_state
        worst = np.maximum(a * lo, a * hi).sum(axis=1)
        needed = worst > rhs - 1e-9 * np.maximum(1.0, np.abs(rhs))
        nv = self._nv
        state_idx = nv + self._rows_state.start + np.flatnonzero(needed)
        return np.concatenate([np.arange(nv + self._rows_state.start), state_idx])

    def _cut(self, dx0: np.ndarray, t: int, x_bar: np.ndarray) -> tuple[np.ndarray, float]:
        """Tangent half-space of ellipsoid t at x_bar: 2 x_bar'P x - x_bar'P x_bar <= alpha + s."""
        p = self.problem
        px = p.terminal.p @ x_bar
        row = np.zeros(self._nv)
        row[:self._nu] = 2.0 * px @ p.gamma[-p.lin.a_c.shape[0]:]
        row[self._i_sigt + p.slack_of_term[t]] = -1.0
        x_free = p.phi[-p.lin.a_c.shape[0]:] @ dx0 + p.term_offsets[t]
        rhs = p.terminal.alpha_p + float(x_bar @ px) - 2.0 * float(px @ x_free)
        return row, rhs

    def _qp_with_penalty(self, f: np.ndarray, bu: np.ndarray, bl: np.ndarray,
                         dx0: np.ndarray, mu: float
                         ) -> tuple[np.ndarray, np.ndarray, int, int]:
        """min F(v) + mu (x_T'P x_T - alpha) over the linear rows, sigma_T fixed at 0.

        x_T is the single constrained terminal state (n_t = 1); returns
        (v, multipliers, flag, iterations).
        """
        p = self.problem
        n = p.lin.a_c.shape[0]
        g_t = p.gamma[-n:]
        x_free = p.phi[-n:] @ dx0 + p.term_offsets[0]
        f_mu = f.copy()
        f_mu[:self._nu] += 2.0 * mu * (g_t.T @ (p.terminal.p @ x_free))
        bu_mu = bu.copy()
        bu_mu[self._i_sigt:self._nv] = 0.0
        if mu == p.settings.terminal_slack_penalty and self._model_slack is not None:
            self._model_slack.update(f=f_mu, bupper=bu_mu, blower=bl)
            x, _, flag, info = self._model_slack.solve()
        else:
            h = self._h.copy()
            h[:self._nu, :self._nu] += 2.0 * mu * self._hess_term
            if self._keep is None:
                self._keep = self._needed_rows(*self._presolve_data)
            keep = self._keep
            rows = keep[keep >= self._nv] - self._nv
            x, _, flag, info = daqp.solve(h, f_mu, self._a[rows], bu_mu[keep], bl[keep],
                                          self._sense[keep], **self._settings)
            lam = np.zeros(self._nv + self._n_rows)
            lam[keep] = np.asarray(info["lam"])
            return x, lam, int(flag), int(info["iterations"])
        return x, np.asarray(info["lam"]), int(flag), int(info["iterations"])

    def _reduced_root(self, f: np.ndarray, bu: np.ndarray, bl: np.ndarray, dx0: np.ndarray,
                      lam: np.ndarray, lo: float, hi: float, tol: float,
                      mu_guess: float | None = None
                      ) -> tuple[float, np.ndarray, bool] | None:
        """Root of q(U(mu)) = alpha with the active set of `lam` held fixed, and a KKT check.

        On the active set the QP min F + mu q is equality-constrained: the
        variables at an active bound are fixed (so is sigma_T = 0), the free ones
        are y = y_p + Z t with Z a null-space basis of the active rows. With
        H_r = Z'H_ff Z = C C', xi = C't and N = M_r C^{-T} (q = ||c_0 + M v||^2,
        M = L'Gamma_T, P = L L'), the thin SVD N = U diag(s) V' (at most 12
        singular values) makes xi(mu) explicit: along V its components are
        -(a_i + mu b_i)/(1 + 2 mu s_i^2), elsewhere -a_i. So q(mu) is a rational
        function, as in the trust-region subproblem. Newton steps on
        psi = q^{-1/2} - alpha^{-1/2} (nearly linear) inside (lo, hi) find the root.
        The point is then checked against the full QP's KKT conditions (primal
        feasibility of every constraint, signs of the active multipliers,
        stationarity): if they hold it is the QP's solution at that mu and no
        QP call is needed.
        Returns (mu, v, kkt_ok) or None when the reduced problem is degenerate.
        """
        p = self.problem
        nv = self._nv
        alpha = p.terminal.alpha_p
        act = np.flatnonzero(lam != 0.0)
        side = np.sign(lam[act])
        fac = self._factors(act, side)
        if fac is None:
            return None
        bound_all = np.where(lam > 0.0, bu, bl)
        v_base = np.zeros(nv)
        v_base[fac.var_act] = bound_all[fac.var_act]
        r_g = bound_all[nv + fac.row_act] - fac.a_g @ v_base
        y_p = fac.pinv @ r_g if fac.row_act.size else np.zeros(fac.free.size)
        if fac.row_act.size and np.max(np.abs(fac.a_gf @ y_p - r_g)) > 1e-8 * max(
                1.0, float(np.max(np.abs(r_g)))):
            return None
        free = fac.free
        v_p = v_base
        v_p[free] += y_p
        c0 = self._l_t @ (p.phi[-p.lin.a_c.shape[0]:] @ dx0 + p.term_offsets[0])
        r0 = c0 + self._m_full @ v_p
        mu = math.sqrt(lo * hi) if lo > 0.0 else min(1.0, 1e-3 * hi)
        if mu_guess is not None and lo < mu_guess < hi:
            mu = mu_guess
        v = v_p
        if fac.z.shape[1]:
            # xi = C't: min 0.5 |xi|^2 + a'xi + mu |r0 + N xi|^2 with
            # xi(mu) = -(I + 2 mu N'N)^{-1}(a + 2 mu N'r0); r(mu) = r0 + N xi(mu)
            # = r0 + U diag(s) xi_par(mu): only the row-space part matters
            a_c = scipy.linalg.solve_triangular(
                fac.chol, fac.z.T @ ((self._h @ v_p)[free] + f[free]), lower=True,
                check_finite=False)
            u_n, sig, vt_n, s2 = fac.u_n, fac.sig, fac.vt_n, fac.s2
            a_par = vt_n @ a_c
            b_par = 2.0 * sig * (u_n.T @ r0)
            for _ in range(50):
                den = 1.0 + mu * s2
                xi_par = -(a_par + mu * b_par) / den
                r = r0 + u_n @ (sig * xi_par)
                q = float(r @ r)
                if abs(q - alpha) <= tol:
                    break
                if q > alpha:
                    lo = max(lo, mu)
                else:
                    hi = min(hi, mu)
                d_xi = -(b_par - s2 * a_par) / den**2
                slope = 2.0 * float(r @ (u_n @ (sig * d_xi)))
                cand = math.nan
                if slope < 0.0 and q > 0.0:
                    cand = mu + (1.0 / math.sqrt(q) - 1.0 / math.sqrt(alpha)) * 2.0 \
                        * q**1.5 / slope
                if not (math.isfinite(cand) and lo < cand < hi):
                    cand = math.sqrt(lo * hi) if lo > 0.0 else 0.1 * mu
                mu = cand
                if hi - lo <= 1e-14 * hi:
                    break
            xi_par = -(a_par + mu * b_par) / (1.0 + mu * s2)
            xi = -a_c + vt_n.T @ (xi_par + a_par)
            t = scipy.linalg.solve_triangular(fac.chol.T, xi, lower=False, check_finite=False)
            v = v_p.copy()
            v[free] += fac.z @ t
        var_act, var_side, row_side = fac.var_act, fac.var_side, fac.row_side
        a_g, a_gf = fac.a_g, fac.a_gf
        # KKT check of the full QP at this mu (sigma_T fixed at 0)
        res_x = c0 + self._m_full @ v
        grad = self._h @ v + f + 2.0 * mu * (self._m_full.T @ res_x)
        lam_g = fac.pinv.T @ -grad[free] if a_gf.shape[0] else np.zeros(0)
        stat = grad[free] + a_gf.T @ lam_g
        stat_ok = np.max(np.abs(stat), initial=0.0) <= 1e-7 * max(
            1.0, float(np.max(np.abs(grad))))
        lam_b = -(grad[var_act] + a_g[:, var_act].T @ lam_g)
        scale = max(1.0, float(np.max(np.abs(np.concatenate([lam_g, lam_b])), initial=0.0)))
        dual_ok = bool(np.all(row_side * lam_g >= -1e-9 * scale)
                       and np.all(var_side * lam_b >= -1e-9 * scale))
        vals = self._full @ v
        bu_f = bu.copy()
        bu_f[self._i_sigt:nv] = 0.0
        ptol = 1e-9 * np.maximum(1.0, np.abs(bu_f))
        primal_ok = bool(np.all(vals <= bu_f + ptol) and np.all(vals >= bl - ptol))
        q = float(res_x @ res_x)
        ok = stat_ok and dual_ok and primal_ok and abs(q - alpha) <= tol and 0.0 < mu
        return mu, v, bool(ok)

    def _factors(self, act: np.ndarray, side: np.ndarray) -> _Factors | None:
        """Null space, Cholesky and thin SVD of the reduced problem of one active set.

        They depend on the active set only (not on x_0, z_0 or mu), so they are
        kept for the last few active sets: in closed loop the active set of the
        multiplier step usually repeats from one step to the next.
        """
        key = act.tobytes() + side.tobytes()
        hit = self._factor_cache.get(key)
        if hit is not None or key in self._factor_cache:
            return hit
        nv = self._nv
        is_var = act < nv
        var_act, var_side = act[is_var], side[is_var]
        keep_var = var_act < self._i_sigt  # sigma_T is fixed at 0
        var_act, var_side = var_act[keep_var], var_side[keep_var]
        row_act, row_side = act[~is_var] - nv, side[~is_var]
        free_mask = np.ones(nv, dtype=bool)
        free_mask[var_act] = False
        free_mask[self._i_sigt:] = False
        free = np.flatnonzero(free_mask)
        a_g = self._a[row_act]
        a_gf = a_g[:, free]
        fac: _Factors | None = None
        if a_gf.shape[0]:
            u_s, s_v, vt = np.linalg.svd(a_gf)
            rank = int(np.sum(s_v > 1e-10 * max(s_v[0], 1.0)))
            pinv = ((u_s[:, :rank] / s_v[:rank]) @ vt[:rank]).T  # pinv(A_gf)
            z = vt[rank:].T
        else:
            pinv = np.zeros((free.size, 0))
            z = np.eye(free.size)
        chol = u_n = sig = vt_n = np.zeros((0, 0))
        ok = True
        if z.shape[1]:
            h_r = z.T @ self._h[np.ix_(free, free)] @ z
            try:
                chol = np.linalg.cholesky(0.5 * (h_r + h_r.T))  # lower: H_r = C C'
            except np.linalg.LinAlgError:
                ok = False
            if ok:
                m_r = self._m_full[:, free] @ z
                n_mat = scipy.linalg.solve_triangular(chol, m_r.T, lower=True,
                                                      check_finite=False).T  # M_r C^{-T}
                u_n, sig, vt_n = np.linalg.svd(n_mat, full_matrices=False)
        if ok:
            fac = _Factors(var_act=var_act, var_side=var_side, row_act=row_act,
                           row_side=row_side, free=free, a_g=a_g, a_gf=a_gf,
                           pinv=pinv, z=z, chol=chol, u_n=u_n, sig=sig, vt_n=vt_n,
                           s2=2.0 * sig * sig)
        if len(self._factor_cache) >= 8:
            self._factor_cache.pop(next(iter(self._factor_cache)))
        self._factor_cache[key] = fac
        return fac

    def _accept(self, v: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """A KKT-verified multiplier step: sigma_T = 0; its active set warms the next step."""
        v = v.copy()
        v[self._i_sigt:self._nv] = 0.0
        self._warm_lam = lam.copy()
        return v

    def _single_ellipsoid(self, f: np.ndarray, bu: np.ndarray, bl: np.ndarray,
                          dx0: np.ndarray, x0: np.ndarray, lam0: np.ndarray, tol: float
                          ) -> tuple[np.ndarray | None, int, int, str]:
        """Exact step for one soft ellipsoid q(U) <= alpha + sigma_T, sigma_T >= 0.

        The KKT multiplier mu of the ellipsoid lies in [0, rho_T]; mu = 0 was ruled
        out by the caller (its QP, (x0, lam0), violates the ellipsoid). At
        mu = rho_T the slack is positive and the problem is the QP
        min F + rho_T (q - alpha): if its solution has q >= alpha it is optimal.
        Otherwise h(mu) = q(U(mu)) - alpha, continuous and non-increasing in mu
        (the derivative of the concave dual function), has a root in (0, rho_T),
        where sigma_T = 0 and the ellipsoid holds with equality (within `tol`).
        Each round solves for the root with the latest QP's active set held
        fixed (`_reduced_root`, linear algebra only) and accepts it when the
        full KKT conditions hold; otherwise a QP at that mu narrows the bracket
        and supplies the next active set (bisection guards against stalls).
        Returns (v, iterations, QP count, how).
        """
        p = self.problem
        rho = p.settings.terminal_slack_penalty
        alpha = p.terminal.alpha_p
        iters = 0
        warm = None
        if self._warm_lam is not None:
            # the previous step's active set usually still holds (closed loop)
            warm = self._reduced_root(f, bu, bl, dx0, self._warm_lam, 0.0, rho, tol,
                                      self._warm_mu)
            if warm is not None and warm[2]:
                self._warm_mu = warm[0]
                return self._accept(warm[1], self._warm_lam), iters, 0, "multiplier"
        lo, hi = 0.0, rho
        n_qp = 0
        rho_checked = False

        def rho_check() -> tuple[np.ndarray | None, str]:
            """The QP at mu = rho_T: positive slack there means it is the optimum."""
            nonlocal iters, n_qp, rho_checked, lam
            rho_checked = True
            x_r, lam, flag_r, it_r = self._qp_with_penalty(f, bu, bl, dx0, rho)
            iters += it_r
            n_qp += 1
            if flag_r not in (1, 2):
                return None, f"DAQP: {DAQP_EXIT.get(flag_r, str(flag_r))}"
            h_r = float(terminal_values(p, dx0, x_r[:self._nu])[0]) - alpha
            if h_r >= -tol:
                x_r = x_r.copy()
                x_r[self._i_sigt:self._nv] = max(h_r, 0.0)
                return x_r, "slack"
            return x_r, f"{h_r!r}"

        lam = lam0
        red = warm  # its root, for the previous active set, is the first guess of mu
        if red is None or not 0.0 < red[0] < rho:
            x_rho, how = rho_check()
            if x_rho is None or how == "slack":
                return x_rho, iters, n_qp, how
            h_rho = float(how)
            h0 = float(terminal_values(p, dx0, x0[:self._nu])[0]) - alpha
            for lam_w in ([lam, lam0] if -h_rho < h0 else [lam0, lam]):
                red = self._reduced_root(f, bu, bl, dx0, lam_w, lo, hi, tol)
                if red is not None and red[2]:
                    self._warm_mu = red[0]
                    return self._accept(red[1], lam_w), iters, n_qp, "multiplier"
        x_hi = None
        for _ in range(40):
            mu = red[0] if red is not None else math.nan
            if not lo < mu < hi:
                mu = math.sqrt(lo * hi) if lo > 0.0 else 1e-3 * hi
            x_mu, lam_mu, flag, it = self._qp_with_penalty(f, bu, bl, dx0, mu)
            iters += it
            n_qp += 1
            if flag not in (1, 2):
                return None, iters, n_qp, f"DAQP: {DAQP_EXIT.get(flag, str(flag))}"
            h_mu = float(terminal_values(p, dx0, x_mu[:self._nu])[0]) - alpha
            if abs(h_mu) <= tol:
                self._warm_lam, self._warm_mu = lam_mu.copy(), mu
                return x_mu, iters, n_qp, "multiplier"
            if h_mu > 0.0:
                lo = mu
            else:
                hi, x_hi = mu, x_mu
            red = self._reduced_root(f, bu, bl, dx0, lam_mu, lo, hi, tol, mu)
            if red is not None and red[2]:  # KKT-verified: optimal whatever mu is
                self._warm_mu = red[0]
                return self._accept(red[1], lam_mu), iters, n_qp, "multiplier"
            if h_mu > 0.0 and not rho_checked:  # the root may be rho_T (positive slack)
                x_rho, how = rho_check()
                if x_rho is None or how == "slack":
                    return x_rho, iters, n_qp, how
                x_hi = x_rho
            if hi - lo <= 1e-14 * hi and x_hi is not None:
                return x_hi, iters, n_qp, "multiplier"
        return None, iters, n_qp, "multiplier search did not converge"

    def _cutting_planes(self, x: np.ndarray, f: np.ndarray, bu: np.ndarray,
                        bl: np.ndarray, dx0: np.ndarray, tol: float
                        ) -> tuple[np.ndarray | None, int, int, str]:
        """Several ellipsoids: Kelley's cutting planes until all hold within `tol`."""
        p = self.problem
        alpha = p.terminal.alpha_p
        cut_rows: list[np.ndarray] = []
        cut_rhs: list[float] = []
        iters = 0
        for n_cuts in range(1, p.settings.max_cuts + 1):
            u = x[:self._nu]
            x_t = p.terminal_nominal(dx0, u)[None, :] + p.term_offsets
            q = np.einsum("ij,jk,ik->i", x_t, p.terminal.p, x_t)
            viol = q - alpha - x[self._i_sigt + p.slack_of_term]
            for t in np.flatnonzero(viol > tol):
                row, rhs = self._cut(dx0, int(t), x_t[t])
                cut_rows.append(row)
                cut_rhs.append(rhs)
            n_c = len(cut_rows)
            a_all = np.vstack([self._a, np.array(cut_rows)])
            bu_all = np.concatenate([bu, np.array(cut_rhs)])
            bl_all = np.concatenate([bl, np.full(n_c, -_INF)])
            sense = np.zeros(bu_all.size, dtype=np.int32)
            x, _, flag, info = daqp.solve(self._h, f, a_all, bu_all, bl_all, sense,
                                          **self._settings)
            iters += int(info["iterations"])
            if flag not in (1, 2):
                return None, iters, n_cuts, f"DAQP: {DAQP_EXIT.get(int(flag), str(flag))}"
            q = terminal_values(p, dx0, x[:self._nu])
            if np.all(q - alpha - x[self._i_sigt + p.slack_of_term] <= tol):
                return x, iters, n_cuts, "cuts"
        return None, iters, p.settings.max_cuts, "cuts exhausted"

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
        q = terminal_values(p, dx0, x[:self._nu])
        path = "daqp"
        n_cuts = 0
        if np.any(q - alpha - x[self._i_sigt + p.slack_of_term] > tol):
            if p.term_offsets.shape[0] == 1:
                x_new, it, n_qp, how = self._single_ellipsoid(f, bu, bl, dx0, x, lam, tol)
                path = "daqp+slack" if how == "slack" else f"daqp+mu({n_qp})"
            else:
                x_new, it, n_cuts, how = self._cutting_planes(x, f, bu, bl, dx0, tol)
                path = f"daqp+cuts({n_cuts})"
            iters += it
            if x_new is None:
                return MPCSolution(u=x[:self._nu].copy(), slack=np.zeros(p.n_slack),
                                   term_slack=np.zeros(p.n_term_slack), cost=float("nan"),
                                   iterations=iters, success=False, accurate=False,
                                   status_text=how, path=path, n_cuts=n_cuts)
            x = x_new
            flag = 1
        u = x[:self._nu].copy()
        lo1, hi1 = self._first_bounds
        u[:N_U] = np.clip(u[:N_U], lo1, hi1)
        slack = np.maximum(x[self._i_sig:self._i_sigt], 0.0)
        if path != "daqp":
            q = terminal_values(p, dx0, u)
        term_slack = np.zeros(p.n_term_slack)
        np.maximum.at(term_slack, p.slack_of_term, q - alpha)
        # DAQP's fval is that of its proximal iterations when H is singular (the
        # epigraph and slack variables enter linearly): evaluate the objective,
        # max_i J_i + penalties (as `solution.objective`, from this step's vectors).
        xz = self._xz
        cost = float(0.5 * u @ p.hess @ u + f[:self._nu] @ u + xz @ p.j0_form @ xz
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

