"""Controller-side model pieces: linearisation, ZOH, terminal ingredients, scenarios.

Seed paper Sec. 3.2: the MPC predicts with the ZOH discretisation of the
linearised f_s; its terminal set is the Chen-Allgower level set of x'Px.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from lpre_controller.linear import linearise, zoh
from lpre_controller.mpc.constraints import input_limits, state_rows
from lpre_controller.mpc.problem import build_problem
from lpre_controller.mpc.terminal import scenario_disturbances
from lpre_controller.settings import MPCSettings
from lpre_plant.model.limits import nominal_limits
from lpre_plant.model.nlss import build_fs

DT = 0.01


@pytest.fixture(scope="module")
def fs():
    return build_fs()


def _points():
    rng = np.random.default_rng(7)
    yield "nominal", np.ones(12), np.ones(5)
    for i in range(2):
        yield (f"perturbed{i}", 1.0 + 0.1 * rng.uniform(-1, 1, 12),
               1.0 + 0.2 * rng.uniform(-1, 1, 5))


POINTS = list(_points())


@pytest.mark.parametrize(("x", "u"), [(p[1], p[2]) for p in POINTS], ids=[p[0] for p in POINTS])
def test_jacobians_match_central_differences(fs, x, u):
    lin = linearise(fs, x, u, DT)
    h = 1e-6
    a_fd = np.column_stack([(fs.rhs(x + h * e, u) - fs.rhs(x - h * e, u)) / (2 * h)
                            for e in np.eye(12)])
    b_fd = np.column_stack([(fs.rhs(x, u + h * e) - fs.rhs(x, u - h * e)) / (2 * h)
                            for e in np.eye(5)])
    scale_a = np.abs(lin.a_c).max()
    np.testing.assert_allclose(lin.a_c, a_fd, rtol=1e-5, atol=1e-6 * scale_a)
    np.testing.assert_allclose(lin.b_c, b_fd, rtol=1e-5, atol=1e-6 * np.abs(lin.b_c).max())


def test_zoh_matches_integration_of_the_continuous_model(fs):
    """x(dt) of dx/dt = A x + B u with u held equals A_d x0 + B_d u (stiff, |lambda| dt ~ 70)."""
    lin = linearise(fs, np.ones(12), np.ones(5), DT)
    rng = np.random.default_rng(3)
    x0 = 0.05 * rng.standard_normal(12)
    du = 0.05 * rng.standard_normal(5)
    sol = solve_ivp(lambda _t, x: lin.a_c @ x + lin.b_c @ du, (0.0, DT), x0, method="Radau",
                    jac=lambda _t, _x: lin.a_c, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(sol.y[:, -1], lin.a_d @ x0 + lin.b_d @ du, rtol=1e-7,
                               atol=1e-10)
    a_d, b_d = zoh(lin.a_c, lin.b_c, 2 * DT)
    np.testing.assert_allclose(a_d, lin.a_d @ lin.a_d, atol=1e-10)  # semigroup
    np.testing.assert_allclose(b_d, lin.a_d @ lin.b_d + lin.b_d, atol=1e-10)


@pytest.fixture(scope="module")
def problem(fs):
    lim = nominal_limits()
    lin = linearise(fs, np.ones(12), np.ones(5), DT)
    return build_problem(lin, MPCSettings(), state_rows(lim, fs.scaling), input_limits(lim))


def test_terminal_p_positive_definite_and_solves_the_lyapunov_equation(problem):
    term = problem.terminal
    assert np.min(np.linalg.eigvalsh(term.p)) > 0.0
    np.testing.assert_allclose(term.p, term.p.T, atol=1e-14)
    assert term.lyapunov_residual() <= 1e-9 * np.abs(term.q_star).max()
    max_re = np.max(np.linalg.eigvals(term.a_k).real)
    assert 0.0 < term.kappa_1_s < -max_re


def _terminal_rows(problem):
    """Every row c'x <= b that u = Kx must keep on the terminal set (deviation variables)."""
    k = problem.terminal.k
    rows = [problem.rows.c, k, -k]
    bounds = [problem.row_b_dev, problem.u_hi_dev, -problem.u_lo_dev]
    return np.vstack(rows), np.concatenate(bounds)


def test_lyapunov_inequality_and_constraints_on_the_terminal_set(problem):
    """On x'Px = alpha_P: u = Kx meets every row and dV/dt <= -x'(Q_K + K'R_K K)x - 2 kappa V."""
    term = problem.terminal
    c, b = _terminal_rows(problem)
    l_inv = np.linalg.inv(np.linalg.cholesky(term.p))  # x = sqrt(alpha) L^-T v, |v| = 1
    rng = np.random.default_rng(11)
    v = rng.standard_normal((2000, 12))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    x = np.sqrt(term.alpha_p) * v @ l_inv
    np.testing.assert_allclose(np.einsum("ij,jk,ik->i", x, term.p, x), term.alpha_p, rtol=1e-9)
    assert np.all(x @ c.T <= b + 1e-12)
    v_dot = np.einsum("ij,jk,ik->i", x, term.a_k.T @ term.p + term.p @ term.a_k, x)
    bound = -np.einsum("ij,jk,ik->i", x, term.q_star, x) - 2 * term.kappa_1_s * term.alpha_p
    assert np.all(v_dot <= bound + 1e-9 * np.abs(bound))


def test_alpha_p_is_the_largest_admissible_level(problem):
    """The binding row is met with equality at its maximiser on the ellipsoid."""
    term = problem.terminal
    c, b = _terminal_rows(problem)
    width = np.einsum("ij,jk,ik->i", c, term.p_inv, c)
    j = int(np.argmin(b * b / width))
    x_star = np.sqrt(term.alpha_p / width[j]) * term.p_inv @ c[j]
    assert x_star @ term.p @ x_star == pytest.approx(term.alpha_p, rel=1e-9)
    assert c[j] @ x_star == pytest.approx(b[j], rel=1e-9)


@pytest.mark.parametrize("mirrored", [False, True], ids=["three", "mirrored"])
def test_scenarios_are_scaled_eigenvectors_of_the_slowest_modes(fs, mirrored):
    lin = linearise(fs, np.ones(12), np.ones(5), DT)
    w = scenario_disturbances(lin.a_c, 3, 0.1, mirrored=mirrored)
    assert w.shape == ((6 if mirrored else 3), 12)
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 0.1, rtol=1e-12)
    lam = np.linalg.eigvals(lin.a_c)
    slow = sorted(lam.real, reverse=True)[:3]
    for wi, lam_i in zip(w[:3], slow, strict=True):
        # A w = lambda w for the real modes (the three slowest of f_s are real)
        np.testing.assert_allclose(lin.a_c @ wi, lam_i * wi, atol=1e-8 * np.abs(lam_i))
        assert np.sum(wi[:4]) >= 0.0
    if mirrored:
        np.testing.assert_allclose(w[3:], -w[:3])
