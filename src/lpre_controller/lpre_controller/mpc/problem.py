"""The robust MPC problem at one reference: prediction, scenarios and condensed QP data.

Seed paper Sec. 3.2, in deviation variables dx = x - x_r, du = u - u_r. With
x_0 the measured deviation and inputs u_1..u_{Nu} (u_{Nu} held up to step
Np+1), scenario i propagates

    x_{i,k} = A_d x_{i,k-1} + B_d u_{min(k,Nu)} + w_{i,k},  k = 1..Np+1,
    z_{i,1} = z_0 + dt K_I x_{z,0},  z_{i,k+1} = z_{i,k} + dt K_I x_{z,i,k},

with cost J_i = (sum_{k<=Np} x_{i,k}'Q x_{i,k} + sum_{k<=Nu} u_k'R u_k
+ sum_{k<=Np} z_{i,k}'S z_{i,k}) dt + x_{i,Np+1}'P x_{i,Np+1}.

Exact reformulation (docs/controllers.md): the disturbances are additive and
known, so x_i = x_nom(u) + D_i and z_i = z_nom(u) + Lambda D_i with offsets
D_i that do not depend on u. Every J_i is therefore the nominal cost J_0(u)
plus an affine term, J_i = J_0(u) + g_i'u + c_i(x_0, z_0), all with the
Hessian of J_0, and min_u max_i J_i = min_{u,s} J_0(u) + s s.t. s >= g_i'u + c_i:
a QP. A state row c'x_{i,k} <= b for all i is c'x_{nom,k} <= b - max_i c'd_{i,k}.
Only the terminal ellipsoids stay quadratic (handled in `solvers/daqp_solver.py`).

This module precomputes every matrix once per reference; a step only forms
vectors from (x_0, z_0, u_prev).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lpre_controller.errors import ControllerError
from lpre_controller.linear import LinearModel, setpoint_rows
from lpre_controller.mpc.constraints import InputLimits, StateRows
from lpre_controller.mpc.offset_free import TargetShift
from lpre_controller.mpc.terminal import Terminal, scenario_disturbances, terminal_ingredients
from lpre_controller.settings import (
    N_U,
    N_X,
    DisturbanceProfile,
    IntegralStates,
    MPCSettings,
    SlackGranularity,
    TerminalScope,
)

__all__ = ["XZ_INDEX", "MPCProblem", "build_problem", "integral_rows"]

XZ_INDEX = (2, 7, 8, 9, 10)  # p_CC, mdot_VCH, mdot_VCO, mdot_VGH, mdot_VGO (Sec. 2)


@dataclass(frozen=True)
class MPCProblem:
    """Everything the two solver paths need at one reference (deviation variables).

    Shapes use n = 12, m = 5, nz = 5, N1 = Np + 1, n_r state rows per step,
    n_s scenarios, n_t terminal ellipsoids; decision inputs U = (u_1..u_Nu).
    """

    settings: MPCSettings
    lin: LinearModel
    terminal: Terminal
    rows: StateRows
    inputs: InputLimits
    w: np.ndarray  # (n_s, n) scenario disturbances
    w_steps: np.ndarray  # (n_s, N1, n) w_{i,k} for k = 1..N1
    offsets: np.ndarray  # (n_s, N1 * n) D_i
    phi: np.ndarray  # (N1 n, n) free response
    gamma: np.ndarray  # (N1 n, Nu m) forced response
    c_z: np.ndarray  # (nz, n) the integrated quantities C_z dx
    lam: np.ndarray  # (Np nz, N1 n) z from the predicted states
    psi: np.ndarray  # (Np nz, n) z from x_0 (direct and through phi)
    t_z: np.ndarray  # (Np nz, nz) z from z_0
    w_x: np.ndarray  # (N1 n, N1 n) state weights, dt Q blocks then P
    s_bar: np.ndarray  # (Np nz,) dt S diagonal
    r_bar: np.ndarray  # (Nu m,) dt R diagonal
    hess: np.ndarray  # (Nu m, Nu m) Hessian of J_0 in the form 0.5 U'HU
    f_x: np.ndarray  # (Nu m, n) gradient of J_0 at U = 0 w.r.t. x_0
    f_z: np.ndarray  # (Nu m, nz) ... w.r.t. z_0
    g: np.ndarray  # (n_s, Nu m) linear terms g_i
    c_x: np.ndarray  # (n_s, n) c_i = c_x x_0 + c_zz z_0 + c_c
    c_zz: np.ndarray  # (n_s, nz)
    c_c: np.ndarray  # (n_s,)
    row_b_dev: np.ndarray  # (n_r,) row bounds at x_r (deviation)
    a_state: np.ndarray  # (N1 n_r, Nu m) stacked rows on U
    n_state: np.ndarray  # (N1 n_r, n) stacked rows on x_0
    b_state: np.ndarray  # (N1 n_r,) tightened bounds (worst scenario offset removed)
    slack_of_row: np.ndarray  # (N1 n_r,) index of each stacked row's slack
    n_slack: int
    slack_names: tuple[str, ...]
    term_offsets: np.ndarray  # (n_t, n) offsets of the terminal states
    slack_of_term: np.ndarray  # (n_t,) index of each ellipsoid's terminal slack
    n_term_slack: int
    j0_form: np.ndarray  # (n + nz, n + nz) J_0(U = 0) as a quadratic form of (x_0, z_0)
    u_lo_dev: np.ndarray  # (m,) u_min - u_r
    u_hi_dev: np.ndarray  # (m,) u_max - u_r
    rate_step: np.ndarray  # (m,) rate_max dt

    @property
    def n_u_dec(self) -> int:
        return self.settings.n_u * N_U

    @property
    def n_steps(self) -> int:
        return self.settings.n_p + 1

    def input_index(self, k: int) -> int:
        """0-based input block used to reach predicted state k (1..Np+1)."""
        return min(k, self.settings.n_u) - 1

    def first_move_bounds(self, u_prev: np.ndarray, shift: TargetShift | None = None
                          ) -> tuple[np.ndarray, np.ndarray]:
        """Deviation bounds of u_1 from the section bounds and the rate limit.

        With a target shift the decision inputs are du - du_s, so the bounds move
        by -du_s (offset-free correction, `offset_free.py`).
        """
        lo, hi = self.inputs.first_move_bounds(u_prev, self.settings.dt_s)
        lo, hi = lo - self.lin.u_r, hi - self.lin.u_r
        if shift is None:
            return lo, hi
        return lo - shift.du_s, hi - shift.du_s

    def input_bounds(self, shift: TargetShift | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
        """Section bounds of the decision inputs (u_lo_dev, u_hi_dev, moved by -du_s)."""
        if shift is None:
            return self.u_lo_dev, self.u_hi_dev
        return self.u_lo_dev - shift.du_s, self.u_hi_dev - shift.du_s

    def row_shift(self, shift: TargetShift | None) -> np.ndarray:
        """Stacked state-row right-hand-side shift -tile(C_rows dx_s) (zero without shift).

        In primed coordinates x' = dx - dx_s a row c'dx <= b reads c'x' <= b - c'dx_s.
        """
        if shift is None:
            return np.zeros(self.b_state.size)
        return -np.tile(self.rows.c @ shift.dx_s, self.n_steps)

    def nominal_gradient(self, dx0: np.ndarray, z0: np.ndarray) -> np.ndarray:
        return self.f_x @ dx0 + self.f_z @ z0

    def scenario_constants(self, dx0: np.ndarray, z0: np.ndarray) -> np.ndarray:
        return self.c_x @ dx0 + self.c_zz @ z0 + self.c_c

    def nominal_constant(self, dx0: np.ndarray, z0: np.ndarray) -> float:
        """J_0 at U = 0: the quadratic form of (x_0, z_0) in `j0_form`."""
        xz = np.concatenate([dx0, z0])
        return float(xz @ self.j0_form @ xz)

    def state_rhs(self, dx0: np.ndarray, shift: TargetShift | None = None) -> np.ndarray:
        """Right-hand sides of the stacked, tightened state rows on U (before slack).

        dx0 is the deviation the QP sees (dx - dx_s with a target shift)."""
        rhs = self.b_state - self.n_state @ dx0
        return rhs if shift is None else rhs + self.row_shift(shift)

    def terminal_nominal(self, dx0: np.ndarray, u_flat: np.ndarray) -> np.ndarray:
        n = N_X
        return self.phi[-n:] @ dx0 + self.gamma[-n:] @ u_flat

    def simulate(self, dx0: np.ndarray, z0: np.ndarray, u_flat: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Direct recursion of every scenario (no condensing), for checks and reports.

        Returns states (n_s, N1, n), integral states (n_s, Np, nz) and costs J_i (n_s,).
        """
        st = self.settings
        u = u_flat.reshape(st.n_u, N_U)
        a, b = self.lin.a_d, self.lin.b_d
        k_i = np.asarray(st.k_i_diag_1_s)
        q = np.asarray(st.q_diag)
        r = np.asarray(st.r_diag)
        s = np.asarray(st.s_diag)
        n_s = self.w.shape[0]
        xs = np.zeros((n_s, self.n_steps, N_X))
        zs = np.zeros((n_s, st.n_p, self.c_z.shape[0]))
        costs = np.zeros(n_s)
        u_cost = float(sum(uk @ (r * uk) for uk in u)) * st.dt_s
        for i in range(n_s):
            x = dx0.copy()
            z = z0.copy()
            j = u_cost
            for k in range(1, self.n_steps + 1):
                z_next = z + st.dt_s * k_i * (self.c_z @ x)
                x = a @ x + b @ u[self.input_index(k)] + self.w_steps[i, k - 1]
                xs[i, k - 1] = x
                if k <= st.n_p:
                    zs[i, k - 1] = z_next
                    z = z_next
                    j += st.dt_s * (x @ (q * x) + z @ (s * z))
            j += x @ self.terminal.p @ x
            costs[i] = j
        return xs, zs, costs


def _prediction(a: np.ndarray, b: np.ndarray, n_p: int, n_u: int) -> tuple[np.ndarray,
                                                                             np.ndarray]:
    n, m = b.shape
    n1 = n_p + 1
    phi = np.zeros((n1 * n, n))
    gam = np.zeros((n1 * n, n_u * m))
    ak = np.eye(n)
    g_prev = np.zeros((n, n_u * m))
    for k in range(1, n1 + 1):
        ak = a @ ak
        phi[(k - 1) * n:k * n] = ak
        g_k = a @ g_prev
        j = min(k, n_u) - 1
        g_k[:, j * m:(j + 1) * m] += b
        gam[(k - 1) * n:k * n] = g_k
        g_prev = g_k
    return phi, gam


def integral_rows(settings: MPCSettings, scaling: object, x_r: np.ndarray) -> np.ndarray:
    """C_z (n_z x 12): the integrated quantities are C_z dx (x_z or the setpoint rows)."""
    if settings.integral_states == IntegralStates.SETPOINTS:
        return setpoint_rows(scaling, x_r)
    c_z = np.zeros((len(XZ_INDEX), N_X))
    c_z[np.arange(len(XZ_INDEX)), list(XZ_INDEX)] = 1.0
    return c_z


def build_problem(lin: LinearModel, settings: MPCSettings, rows: StateRows,
                  inputs: InputLimits, scaling: object | None = None) -> MPCProblem:
    """Precompute the MPC problem at the reference of `lin` (see the module docstring).

    scaling (the model's `Scaling`) is needed for `integral_states = setpoints`.
    """
    st = settings
    if abs(lin.dt_s - st.dt_s) > 1e-12:
        raise ControllerError(f"linear model discretised at {lin.dt_s} s, settings want "
                              f"{st.dt_s} s")
    if st.integral_states == IntegralStates.SETPOINTS and scaling is None:
        raise ControllerError("integral_states = setpoints needs the model's scaling")
    c_z = integral_rows(st, scaling, lin.x_r)
    n, nz = N_X, c_z.shape[0]
    n_p, n_u = st.n_p, st.n_u
    n1 = n_p + 1
    dt = st.dt_s

    row_b_dev = rows.deviation_bounds(lin.x_r)
    u_lo_dev = inputs.u_min - lin.u_r
    u_hi_dev = inputs.u_max - lin.u_r
    terminal = terminal_ingredients(
        lin, np.diag(st.q_k), np.diag(st.r_k), st.kappa_fraction, rows.c, row_b_dev,
        rows.names, u_lo_dev, u_hi_dev,
    )

    phi, gam = _prediction(lin.a_d, lin.b_d, n_p, n_u)

    w = scenario_disturbances(lin.a_c, st.n_scenarios, st.disturbance_modulus,
                              st.mirror_scenarios)
    n_s = w.shape[0]
    w_steps = np.zeros((n_s, n1, n))
    if st.disturbance_profile == DisturbanceProfile.CONSTANT:
        w_steps[:] = w[:, None, :]
    else:
        w_steps[:, 0, :] = w
    offsets = np.zeros((n_s, n1 * n))
    for i in range(n_s):
        d = np.zeros(n)
        for k in range(n1):
            d = lin.a_d @ d + w_steps[i, k]
            offsets[i, k * n:(k + 1) * n] = d

    kic = dt * np.diag(np.asarray(st.k_i_diag_1_s)) @ c_z  # (nz, n)
    lam = np.zeros((n_p * nz, n1 * n))
    xi = np.zeros((n_p * nz, n))
    t_z = np.zeros((n_p * nz, nz))
    for k in range(1, n_p + 1):
        blk = slice((k - 1) * nz, k * nz)
        xi[blk] = kic
        t_z[blk] = np.eye(nz)
        for ell in range(1, k):
            lam[blk, (ell - 1) * n:ell * n] = kic
    psi = xi + lam @ phi

    w_x = np.zeros((n1 * n, n1 * n))
    for k in range(n_p):
        w_x[k * n:(k + 1) * n, k * n:(k + 1) * n] = dt * np.diag(st.q_diag)
    w_x[n_p * n:, n_p * n:] = terminal.p
    s_bar = dt * np.tile(np.asarray(st.s_diag), n_p)
    r_bar = dt * np.tile(np.asarray(st.r_diag), n_u)

    lg = lam @ gam  # (Np nz, Nu m)
    wg = w_x @ gam
    hess = 2.0 * (gam.T @ wg + np.diag(r_bar) + lg.T @ (s_bar[:, None] * lg))
    hess = 0.5 * (hess + hess.T)
    f_x = 2.0 * (wg.T @ phi + lg.T @ (s_bar[:, None] * psi))
    f_z = 2.0 * (lg.T @ (s_bar[:, None] * t_z))

    lam_d = offsets @ lam.T  # (n_s, Np nz)
    g = 2.0 * (offsets @ wg + (lam_d * s_bar) @ lg)
    c_x = 2.0 * (offsets @ w_x @ phi + (lam_d * s_bar) @ psi)
    c_zz = 2.0 * ((lam_d * s_bar) @ t_z)
    c_c = np.einsum("ij,jk,ik->i", offsets, w_x, offsets) + np.sum(lam_d**2 * s_bar, axis=1)

    n_r = rows.c.shape[0]
    c_big = np.kron(np.eye(n1), rows.c)  # (N1 n_r, N1 n)
    a_state = c_big @ gam
    n_state = c_big @ phi
    worst = np.max(offsets @ c_big.T, axis=0)  # (N1 n_r,)
    b_state = np.tile(row_b_dev, n1) - worst
    if st.slack_granularity == SlackGranularity.FAMILY:
        slack_of_row = np.tile(np.arange(n_r), n1)
        n_slack = n_r
        slack_names = rows.names
    else:
        slack_of_row = np.arange(n1 * n_r)
        n_slack = n1 * n_r
        slack_names = tuple(f"{name}@{k}" for k in range(1, n1 + 1) for name in rows.names)

    if st.terminal_scope == TerminalScope.SCENARIOS:
        term_offsets = offsets[:, -n:].copy()
    else:
        term_offsets = np.zeros((1, n))
    n_t = term_offsets.shape[0]
    if st.slack_granularity == SlackGranularity.FAMILY:
        slack_of_term = np.zeros(n_t, dtype=int)
        n_term_slack = 1
    else:
        slack_of_term = np.arange(n_t)
        n_term_slack = n_t

    e_x = np.hstack([phi, np.zeros((n1 * n, nz))])  # free responses in (x_0, z_0)
    e_z = np.hstack([psi, t_z])
    j0_form = e_x.T @ w_x @ e_x + e_z.T @ (s_bar[:, None] * e_z)
    j0_form = 0.5 * (j0_form + j0_form.T)

    return MPCProblem(
        settings=st, j0_form=j0_form, lin=lin, terminal=terminal, rows=rows, inputs=inputs, w=w,
        w_steps=w_steps, offsets=offsets, phi=phi, gamma=gam, c_z=c_z, lam=lam, psi=psi,
        t_z=t_z, w_x=w_x, s_bar=s_bar, r_bar=r_bar, hess=hess, f_x=f_x, f_z=f_z, g=g,
        c_x=c_x, c_zz=c_zz, c_c=c_c, row_b_dev=row_b_dev, a_state=a_state,
        n_state=n_state, b_state=b_state, slack_of_row=slack_of_row, n_slack=n_slack,
        slack_names=slack_names, term_offsets=term_offsets, slack_of_term=slack_of_term,
        n_term_slack=n_term_slack, u_lo_dev=u_lo_dev, u_hi_dev=u_hi_dev,
        rate_step=inputs.rate_max_1_s * dt,
    )
