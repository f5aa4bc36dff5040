"""Reference MPC path: the paper's formulation (Sec. 3.2, problem (algo)) with IPOPT.

Every scenario trajectory x_i and integral trajectory z_i is a decision
variable and the dynamics are equality constraints; the min-max is the
epigraph form min gamma s.t. J(x_i, u, z_i) <= gamma, with the same soft
state rows (shared slacks), hard section and rate bounds and terminal
ellipsoids as the fast path. With `terminal_scope = nominal` an undisturbed
trajectory x_0 is added to carry the terminal constraint.

The NLP is built once per settings and limits; everything that depends on
the reference (A_d, B_d, w_i, P, alpha_P, row bounds) and on the step
(x_0, z_0) is a parameter, so a new reference costs no rebuild. IPOPT's
return status is checked on every call.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from lpre_controller.mpc.constraints import StateRows
from lpre_controller.mpc.offset_free import TargetShift
from lpre_controller.mpc.problem import MPCProblem
from lpre_controller.mpc.solution import MPCSolution
from lpre_controller.settings import N_U, N_X, MPCSettings, SlackGranularity, TerminalScope

__all__ = ["ReferenceSolver"]

_OK = {"Solve_Succeeded"}
_ACCEPTABLE = {"Solved_To_Acceptable_Level"}


class ReferenceSolver:
    """IPOPT on the full (uncondensed) robust MPC problem, parameterised by reference."""

    def __init__(self, settings: MPCSettings, rows: StateRows) -> None:
        st = settings
        self.settings = st
        n, m, nz = N_X, N_U, st.n_z
        n_p, n_u = st.n_p, st.n_u
        n_s = st.n_scenarios * (2 if st.mirror_scenarios else 1)
        n1 = n_p + 1
        n_r = rows.c.shape[0]
        dt = st.dt_s
        nominal_traj = st.terminal_scope == TerminalScope.NOMINAL
        n_traj = n_s + (1 if nominal_traj else 0)
        if st.slack_granularity == SlackGranularity.FAMILY:
            n_slack = n_r
            n_term_slack = 1
        else:
            n_slack = n1 * n_r
            n_term_slack = 1 if nominal_traj else n_s
        self._n_slack = n_slack
        self._n_term_slack = n_term_slack

        # parameters
        p_dx0 = ca.SX.sym("dx0", n)
        p_z0 = ca.SX.sym("z0", nz)
        p_a = ca.SX.sym("A_d", n, n)
        p_b = ca.SX.sym("B_d", n, m)
        p_w = ca.SX.sym("w", n_s * n1 * n)  # w_{i,k}, i-major then k
        p_p = ca.SX.sym("P", n, n)
        p_alpha = ca.SX.sym("alpha_P")
        p_bdev = ca.SX.sym("b_dev", n_r)
        p_cz = ca.SX.sym("C_z", nz, n)
        params = [p_dx0, p_z0, ca.vec(p_a), ca.vec(p_b), p_w, ca.vec(p_p), p_alpha, p_bdev,
                  ca.vec(p_cz)]
        self._param_sizes = [int(v.numel()) for v in params]

        # decision variables
        v_u = ca.SX.sym("U", m, n_u)
        v_x = [ca.SX.sym(f"X{i}", n, n1) for i in range(n_traj)]
        v_z = [ca.SX.sym(f"Z{i}", nz, n_p) for i in range(n_traj)]
        v_gamma = ca.SX.sym("gamma")
        v_sig = ca.SX.sym("sigma", n_slack)
        v_sigt = ca.SX.sym("sigma_T", n_term_slack)
        dec = [ca.vec(v_u)] + [ca.vec(x) for x in v_x] + [ca.vec(z) for z in v_z]
        dec += [v_gamma, v_sig, v_sigt]
        x_all = ca.vertcat(*dec)
        self._n_dec = int(x_all.numel())
        self._i_gamma = m * n_u + n_traj * (n * n1 + nz * n_p)
        self._i_sig = self._i_gamma + 1
        self._i_sigt = self._i_sig + n_slack

        q = ca.DM(np.diag(st.q_diag))
        r = ca.DM(np.diag(st.r_diag))
        s = ca.DM(np.diag(np.asarray(st.s_diag)))
        kic = ca.DM(dt * np.diag(np.asarray(st.k_i_diag_1_s)))
        c_rows = ca.DM(rows.c)

        g_eq: list[ca.SX] = []
        g_cost: list[ca.SX] = []
        g_state: list[ca.SX] = []
        g_term: list[ca.SX] = []
        u_cost: Any = 0  # a CasADi expression once the first term is added
        for k in range(n_u):
            u_cost += ca.bilin(r, v_u[:, k], v_u[:, k])
        for i in range(n_traj):
            x_prev = p_dx0
            z_prev = p_z0
            cost = u_cost * dt
            for k in range(1, n1 + 1):
                uk = v_u[:, min(k, n_u) - 1]
                if i < n_s:
                    base = (i * n1 + (k - 1)) * n
                    wk = p_w[base:base + n]
                else:
                    wk = ca.SX.zeros(n)
                g_eq.append(v_x[i][:, k - 1] - (ca.mtimes(p_a, x_prev) + ca.mtimes(p_b, uk)
                                                + wk))
                if k <= n_p:
                    z_next = z_prev + ca.mtimes(kic, ca.mtimes(p_cz, x_prev))
                    g_eq.append(v_z[i][:, k - 1] - z_next)
                    z_prev = v_z[i][:, k - 1]
                x_prev = v_x[i][:, k - 1]
                if k <= n_p:
                    cost += dt * (ca.bilin(q, x_prev, x_prev) + ca.bilin(s, z_prev, z_prev))
                if i < n_s:
                    rows_k = ca.mtimes(c_rows, x_prev)
                    if st.slack_granularity == SlackGranularity.FAMILY:
                        sig = v_sig
                    else:
                        sig = v_sig[(k - 1) * n_r:k * n_r]
                    g_state.append(rows_k - sig - p_bdev)
            cost += ca.bilin(p_p, x_prev, x_prev)
            if i < n_s:
                g_cost.append(cost - v_gamma)
            in_scope = (i == n_s) if nominal_traj else True
            if in_scope:
                t_idx = 0 if n_term_slack == 1 else i
                g_term.append(ca.bilin(p_p, x_prev, x_prev) - v_sigt[t_idx] - p_alpha)
        g_rate = [v_u[:, k] - v_u[:, k - 1] for k in range(1, n_u)]

        g_parts = [ca.vertcat(*g_eq), ca.vertcat(*g_cost), ca.vertcat(*g_state),
                   ca.vertcat(*g_term)]
        if g_rate:
            g_parts.append(ca.vertcat(*g_rate))
        g = ca.vertcat(*g_parts)
        n_eq = int(ca.vertcat(*g_eq).numel())
        n_ineq = int(ca.vertcat(*g_cost).numel() + ca.vertcat(*g_state).numel()
                     + ca.vertcat(*g_term).numel())
        n_rate = (n_u - 1) * m
        self._g_layout = (n_eq, n_ineq, n_rate)
        obj = v_gamma + st.state_slack_penalty * ca.sum1(v_sig) \
            + st.terminal_slack_penalty * ca.sum1(v_sigt)
        nlp = {"x": x_all, "p": ca.vertcat(*params), "f": obj, "g": g}
        opts: dict[str, Any] = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": st.ipopt_tol,
            "ipopt.max_iter": st.ipopt_max_iter,
            "ipopt.bound_relax_factor": 0.0,
            "ipopt.mu_strategy": "adaptive",
        }
        self._solver = ca.nlpsol("lpre_mpc_reference", "ipopt", nlp, opts)
        self._n_u, self._n_p = n_u, n_p

    def _parameters(self, problem: MPCProblem, dx0: np.ndarray, z0: np.ndarray,
                    shift: TargetShift | None = None) -> np.ndarray:
        lin = problem.lin
        b_dev = problem.row_b_dev if shift is None else \
            problem.row_b_dev - problem.rows.c @ shift.dx_s
        return np.concatenate([
            dx0, z0, lin.a_d.ravel(order="F"), lin.b_d.ravel(order="F"),
            problem.w_steps.ravel(), problem.terminal.p.ravel(order="F"),
            [problem.terminal.alpha_p], b_dev, problem.c_z.ravel(order="F"),
        ])

    def solve(self, problem: MPCProblem, dx0: np.ndarray, z0: np.ndarray,
              u_prev: np.ndarray, shift: TargetShift | None = None) -> MPCSolution:
        """Solve the paper's NLP at this step; the status is always checked.

        With a target shift (offset-free correction) dx0 is dx - dx_s, the
        inputs are du - du_s: section bounds move by -du_s and the state-row
        bounds by -C_rows dx_s, as on the fast path.
        """
        m, n_u = N_U, self._n_u
        lbx = np.full(self._n_dec, -np.inf)
        ubx = np.full(self._n_dec, np.inf)
        lo1, hi1 = problem.first_move_bounds(u_prev, shift)
        u_lo, u_hi = problem.input_bounds(shift)
        lbx[:m] = lo1
        ubx[:m] = hi1
        for k in range(1, n_u):
            lbx[k * m:(k + 1) * m] = u_lo
            ubx[k * m:(k + 1) * m] = u_hi
        lbx[self._i_sig:] = 0.0
        n_eq, n_ineq, n_rate = self._g_layout
        lbg = np.concatenate([np.zeros(n_eq), np.full(n_ineq, -np.inf),
                              -np.tile(problem.rate_step, n_u - 1)])
        ubg = np.concatenate([np.zeros(n_eq), np.zeros(n_ineq),
                              np.tile(problem.rate_step, n_u - 1)])
        x0 = np.zeros(self._n_dec)
        u_dev = u_prev - problem.lin.u_r if shift is None else \
            u_prev - problem.lin.u_r - shift.du_s
        x0[:m * n_u] = np.tile(np.clip(u_dev, u_lo, u_hi), n_u)
        x0[:m] = np.clip(x0[:m], lo1, hi1)
        res = self._solver(x0=x0, p=self._parameters(problem, dx0, z0, shift), lbx=lbx,
                           ubx=ubx, lbg=lbg, ubg=ubg)
        stats = self._solver.stats()
        status = str(stats.get("return_status", "unknown"))
        ok = status in _OK
        acceptable = status in _ACCEPTABLE
        x = np.asarray(res["x"]).ravel()
        u = x[:m * n_u].copy()
        u[:m] = np.clip(u[:m], lo1, hi1)
        slack = np.maximum(x[self._i_sig:self._i_sigt], 0.0)
        term_slack = np.maximum(x[self._i_sigt:], 0.0)
        return MPCSolution(u=u, slack=slack, term_slack=term_slack,
                           cost=float(res["f"]), iterations=int(stats.get("iter_count", 0)),
                           success=ok or acceptable, accurate=ok,
                           status_text=f"IPOPT: {status}", path="ipopt")
