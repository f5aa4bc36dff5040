"""Terminal ingredients of the quasi-infinite-horizon MPC and the disturbance scenarios.

Seed paper Sec. 3.2 after Chen & Allgower (1998):
* K: LQR gain of the continuous linearisation with weights (Q_K, R_K), sign
  convention u = K x, so A_K = A_c + B_c K is Hurwitz;
* P: solution of (A_K + kappa I)'P + P(A_K + kappa I) = -(Q_K + K'R_K K),
  0 < kappa < -max Re eig(A_K);
* alpha_P: the largest level set {x'Px <= alpha} on which u = Kx keeps every
  linear state and input row c'x <= b (deviation variables at the reference,
  b > 0): max_{x'Px<=alpha} c'x = sqrt(alpha c'P^{-1}c), hence
  alpha_P = min_j b_j^2 / (c_j'P^{-1}c_j). On that set the Lyapunov
  inequality d/dt(x'Px) <= -x'(Q_K + K'R_K K)x holds along the linear model
  closed by u = Kx, and the set is invariant (Chen & Allgower, Lemma 1,
  exact here because the model is linear).
* Scenarios: the disturbances w_i of the min-max problem point along the real
  eigenvectors (real parts of complex pairs) of A_c of the slowest modes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from lpre_controller.errors import ControllerError, SolverError
from lpre_controller.linear import LinearModel

__all__ = ["Terminal", "terminal_ingredients", "scenario_disturbances", "lqr_continuous"]

_ORIENT_STATES = (0, 1, 2, 3)  # omega_H, omega_O, p_CC, p_GG


def lqr_continuous(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Continuous LQR gain K (u = K x) from the algebraic Riccati equation."""
    try:
        x = scipy.linalg.solve_continuous_are(a, b, q, r)
    except (np.linalg.LinAlgError, ValueError) as err:
        raise SolverError(f"continuous Riccati equation failed: {err}") from err
    if not np.all(np.isfinite(x)):
        raise SolverError("continuous Riccati equation returned non-finite values")
    return -np.linalg.solve(r, b.T @ x)


@dataclass(frozen=True)
class Terminal:
    """K (5x12), A_K, kappa [1/s], P (12x12, SPD), P^{-1} and alpha_P; `binding` names
    the row that sets alpha_P."""

    k: np.ndarray
    a_k: np.ndarray
    kappa_1_s: float
    p: np.ndarray
    p_inv: np.ndarray
    alpha_p: float
    binding: str
    q_star: np.ndarray  # Q_K + K'R_K K

    def lyapunov_residual(self) -> float:
        """Largest element of (A_K + kI)'P + P(A_K + kI) + Q_K + K'R_K K (should be ~0)."""
        ak = self.a_k + self.kappa_1_s * np.eye(self.a_k.shape[0])
        return float(np.max(np.abs(ak.T @ self.p + self.p @ ak + self.q_star)))


def terminal_ingredients(
    lin: LinearModel,
    q_k: np.ndarray,
    r_k: np.ndarray,
    kappa_fraction: float,
    rows_c: np.ndarray,
    rows_b: np.ndarray,
    row_names: tuple[str, ...],
    u_min_dev: np.ndarray,
    u_max_dev: np.ndarray,
) -> Terminal:
    """K, P and alpha_P at a reference (see the module docstring).

    rows_c, rows_b: state rows c'dx <= b in deviation variables; u_min_dev,
    u_max_dev: section bounds minus u_r. Rows whose bound is not positive
    (the reference itself on or outside the boundary) give alpha_P = 0, which
    is reported, not hidden: the terminal set then shrinks to the reference.
    """
    k = lqr_continuous(lin.a_c, lin.b_c, q_k, r_k)
    a_k = lin.a_c + lin.b_c @ k
    max_re = float(np.max(np.linalg.eigvals(a_k).real))
    if not max_re < 0.0:
        raise SolverError(f"A_c + B_c K is not Hurwitz (max Re eig = {max_re:.3g})")
    kappa = kappa_fraction * (-max_re)
    q_star = q_k + k.T @ r_k @ k
    n = lin.a_c.shape[0]
    shifted = a_k + kappa * np.eye(n)
    try:
        p = scipy.linalg.solve_continuous_lyapunov(shifted.T, -q_star)
    except (np.linalg.LinAlgError, ValueError) as err:
        raise SolverError(f"Lyapunov equation failed: {err}") from err
    p = 0.5 * (p + p.T)
    eig_p = np.linalg.eigvalsh(p)
    if not eig_p[0] > 0.0:
        raise SolverError(f"terminal P is not positive definite (min eig {eig_p[0]:.3g})")
    p_inv = np.linalg.inv(p)
    p_inv = 0.5 * (p_inv + p_inv.T)

    c_all = [rows_c]
    b_all = [rows_b]
    names = list(row_names)
    m = k.shape[0]
    for j in range(m):
        c_all.append(np.vstack([k[j], -k[j]]))
        b_all.append(np.array([u_max_dev[j], -u_min_dev[j]]))
        names.extend([f"u{j}_max (u=Kx)", f"u{j}_min (u=Kx)"])
    c = np.vstack(c_all)
    b = np.concatenate(b_all)
    if not np.all(np.isfinite(b)):
        raise ControllerError("alpha_P: every row bound must be finite")
    width = np.einsum("ij,jk,ik->i", c, p_inv, c)
    with np.errstate(divide="ignore"):
        alpha_rows = np.where(b > 0.0, b * b / width, 0.0)
    j = int(np.argmin(alpha_rows))
    return Terminal(k=k, a_k=a_k, kappa_1_s=kappa, p=p, p_inv=p_inv,
                    alpha_p=float(alpha_rows[j]), binding=names[j], q_star=q_star)


def scenario_disturbances(a_c: np.ndarray, n_scenarios: int, modulus: float,
                          mirrored: bool = False) -> np.ndarray:
    """Disturbance vectors w_i (n_scenarios x 12) along the slowest modes of A_c.

    With `mirrored`, each direction also enters with the opposite sign
    (2 n_scenarios vectors: +w_1..+w_n, -w_1..-w_n).

    Eigenvalues are ordered by decreasing real part (slowest first); a complex
    pair counts once, by the real part of its eigenvector. Each vector is
    scaled to 2-norm `modulus` and oriented so that its components on the
    turbopump speeds and the chamber pressures sum to a non-negative value
    (the side of the speed and pressure limits).
    """
    lam, vec = np.linalg.eig(a_c)
    order = np.argsort(-lam.real, kind="stable")
    out: list[np.ndarray] = []
    used_pairs: list[complex] = []
    for idx in order:
        lam_i = lam[idx]
        if abs(lam_i.imag) > 0.0:
            if any(abs(lam_i - np.conj(p)) < 1e-9 * max(1.0, abs(lam_i)) for p in used_pairs):
                continue
            used_pairs.append(complex(lam_i))
        v = np.real(vec[:, idx])
        norm = np.linalg.norm(v)
        if norm == 0.0:
            continue
        v = v / norm
        if np.sum(v[list(_ORIENT_STATES)]) < 0.0:
            v = -v
        out.append(modulus * v)
        if len(out) == n_scenarios:
            break
    if len(out) < n_scenarios:
        raise ControllerError(f"only {len(out)} distinct real mode directions for "
                              f"{n_scenarios} scenarios")
    w = np.array(out)
    return np.vstack([w, -w]) if mirrored else w
