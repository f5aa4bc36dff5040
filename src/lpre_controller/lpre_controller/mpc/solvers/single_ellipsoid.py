"""The exact step for one soft terminal ellipsoid (terminal set on the nominal prediction).

When the condensed QP's solution violates the single ellipsoid
q(U) = x_T'P x_T <= alpha_P + sigma_T, its KKT multiplier mu in [0, rho_T] is
found exactly: by equality-constrained solves on a QP's active set with a
KKT check (`SingleEllipsoid._reduced_root`, linear algebra only, on the
factors of `SingleEllipsoid._factors`), and QPs at trial values of mu
(`PenaltyQP`, supplied by the solver) where that check fails. The active set
and multiplier of the last accepted step warm-start the next one, and the
factors of the last few active sets are kept.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from lpre_controller.mpc.solution import terminal_values
from lpre_controller.mpc.solvers.condensed_qp import DAQP_EXIT, CondensedQP

__all__ = ["SingleEllipsoid", "PenaltyQP"]

PenaltyQP = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float],
                     tuple[np.ndarray, np.ndarray, int, int]]
"""(f, bu, bl, dx0, mu) -> (v, multipliers, DAQP flag, iterations) of
min F(v) + mu (x_T'P x_T - alpha) over the QP's rows with sigma_T fixed at 0."""


@dataclass(frozen=True)
class _Factors:
    """Active-set data of the multiplier step (see `SingleEllipsoid._factors`)."""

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


class SingleEllipsoid:
    """Multiplier search for the one terminal ellipsoid of a `CondensedQP`, with its warm start."""

    def __init__(self, qp: CondensedQP) -> None:
        self.qp = qp
        problem = qp.problem
        n = problem.lin.a_c.shape[0]
        g_t = problem.gamma[-n:]
        l_p = np.linalg.cholesky(problem.terminal.p)  # P = L L'
        self._l_t = l_p.T
        self._m_full = np.zeros((n, qp.nv))
        self._m_full[:, :qp.nu] = l_p.T @ g_t
        self._warm_lam: np.ndarray | None = None  # active set of the last multiplier step
        self._warm_mu: float | None = None  # and its multiplier
        self._factor_cache: dict[bytes, _Factors | None] = {}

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
        qp = self.qp
        p = qp.problem
        nv = qp.nv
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
                fac.chol, fac.z.T @ ((qp.h @ v_p)[free] + f[free]), lower=True,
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
        grad = qp.h @ v + f + 2.0 * mu * (self._m_full.T @ res_x)
        lam_g = fac.pinv.T @ -grad[free] if a_gf.shape[0] else np.zeros(0)
        stat = grad[free] + a_gf.T @ lam_g
        stat_ok = np.max(np.abs(stat), initial=0.0) <= 1e-7 * max(
            1.0, float(np.max(np.abs(grad))))
        lam_b = -(grad[var_act] + a_g[:, var_act].T @ lam_g)
        scale = max(1.0, float(np.max(np.abs(np.concatenate([lam_g, lam_b])), initial=0.0)))
        dual_ok = bool(np.all(row_side * lam_g >= -1e-9 * scale)
                       and np.all(var_side * lam_b >= -1e-9 * scale))
        vals = qp.full @ v
        bu_f = bu.copy()
        bu_f[qp.i_sigt:nv] = 0.0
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
        qp = self.qp
        nv = qp.nv
        is_var = act < nv
        var_act, var_side = act[is_var], side[is_var]
        keep_var = var_act < qp.i_sigt  # sigma_T is fixed at 0
        var_act, var_side = var_act[keep_var], var_side[keep_var]
        row_act, row_side = act[~is_var] - nv, side[~is_var]
        free_mask = np.ones(nv, dtype=bool)
        free_mask[var_act] = False
        free_mask[qp.i_sigt:] = False
        free = np.flatnonzero(free_mask)
        a_g = qp.a[row_act]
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
            h_r = z.T @ qp.h[np.ix_(free, free)] @ z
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
        qp = self.qp
        v = v.copy()
        v[qp.i_sigt:qp.nv] = 0.0
        self._warm_lam = lam.copy()
        return v

    def solve(self, f: np.ndarray, bu: np.ndarray, bl: np.ndarray, dx0: np.ndarray,
              x0: np.ndarray, lam0: np.ndarray, tol: float, penalty_qp: PenaltyQP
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
        full KKT conditions hold; otherwise a QP at that mu (`penalty_qp`)
        narrows the bracket and supplies the next active set (bisection guards
        against stalls). Returns (v, iterations, QP count, how).
        """
        qp = self.qp
        p = qp.problem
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
        lam = lam0  # multipliers of the QP at mu = rho_T once rho_check has run

        def rho_check() -> tuple[np.ndarray | None, str]:
            """The QP at mu = rho_T: positive slack there means it is the optimum."""
            nonlocal iters, n_qp, rho_checked, lam
            rho_checked = True
            x_r, lam, flag_r, it_r = penalty_qp(f, bu, bl, dx0, rho)
            iters += it_r
            n_qp += 1
            if flag_r not in (1, 2):
                return None, f"DAQP: {DAQP_EXIT.get(flag_r, str(flag_r))}"
            h_r = float(terminal_values(p, dx0, x_r[:qp.nu])[0]) - alpha
            if h_r >= -tol:
                x_r = x_r.copy()
                x_r[qp.i_sigt:qp.nv] = max(h_r, 0.0)
                return x_r, "slack"
            return x_r, f"{h_r!r}"

        red = warm  # its root, for the previous active set, is the first guess of mu
        if red is None or not 0.0 < red[0] < rho:
            x_rho, how = rho_check()
            if x_rho is None or how == "slack":
                return x_rho, iters, n_qp, how
            h_rho = float(how)
            h0 = float(terminal_values(p, dx0, x0[:qp.nu])[0]) - alpha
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
            x_mu, lam_mu, flag, it = penalty_qp(f, bu, bl, dx0, mu)
            iters += it
            n_qp += 1
            if flag not in (1, 2):
                return None, iters, n_qp, f"DAQP: {DAQP_EXIT.get(flag, str(flag))}"
            h_mu = float(terminal_values(p, dx0, x_mu[:qp.nu])[0]) - alpha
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
