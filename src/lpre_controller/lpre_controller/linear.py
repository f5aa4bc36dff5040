"""Linearisation of f_s at a reference and its zero-order-hold discretisation.

Seed paper Sec. 3.2: the MPC's prediction model is the linearisation of the
simplified NLSS f_s about the reference (x_r, u_r), discretised with a
zero-order hold at dt = 10 ms:
    dx_{k+1} = A_d dx_k + B_d du_k,  dx = x - x_r,  du = u - u_r.
The Jacobians are CasADi's exact ones. f_s need not vanish at (x_r, u_r)
(a reference from the f_c equilibrium); the residual is kept in
`LinearModel.f_r` for reporting, and the controllers neglect it as the paper
does (the integral action removes the offset it causes).

`setpoint_rows` writes the four tracked quantities (p_CC and the three mixture
ratios) as rows of that model's state, for the MPC and the baselines alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from lpre_controller.errors import ControllerError
from lpre_controller.settings import N_U, N_X

__all__ = ["LinearModel", "linearise", "zoh", "check_reference", "check_vector", "setpoint_rows",
           "TRACKED_NAMES"]

#: The tracked quantities y of `setpoint_rows`, in its row order.
TRACKED_NAMES = ("p_CC", "MR_CC", "MR_GG", "MR_PI")
_I_PCC, _I_VCH, _I_VCO, _I_VGH, _I_VGO = 2, 7, 8, 9, 10


def check_vector(name: str, value: Any, size: int) -> np.ndarray:
    """A finite float vector of `size` elements, or ControllerError."""
    try:
        v = np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError) as err:
        raise ControllerError(f"{name}: expected {size} numbers, got {value!r}") from err
    if v.shape != (size,):
        raise ControllerError(f"{name}: expected {size} elements, got {v.size}")
    if not np.all(np.isfinite(v)):
        raise ControllerError(f"{name}: elements must be finite, got {v}")
    return v


def check_reference(x_r: Any, u_r: Any) -> tuple[np.ndarray, np.ndarray]:
    """Validate a reference (x_r 12 states, u_r 5 sections, non-dimensional)."""
    x = check_vector("x_r", x_r, N_X)
    u = check_vector("u_r", u_r, N_U)
    if np.any(x <= 0.0):
        raise ControllerError(f"x_r: a reference state must be positive, got {x}")
    if np.any(u <= 0.0):
        raise ControllerError(f"u_r: reference sections must be positive, got {u}")
    return x, u


def zoh(a_c: np.ndarray, b_c: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation by the matrix exponential of [[A, B], [0, 0]] dt.

    Exact for a piecewise-constant input; scaling and squaring in `expm`
    copes with the stiff modes of f_s (|lambda| dt ~ 70).
    """
    n, m = b_c.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n] = a_c
    big[:n, n:] = b_c
    e = scipy.linalg.expm(big * dt_s)
    return e[:n, :n].copy(), e[:n, n:].copy()


@dataclass(frozen=True)
class LinearModel:
    """Continuous and ZOH-discrete linearisation of f_s at (x_r, u_r).

    a_c [1/s], b_c [1/s] act on non-dimensional deviations; a_d, b_d map one
    period dt_s. f_r is f_s(x_r, u_r) [1/s] (zero at an f_s equilibrium).
    """

    x_r: np.ndarray
    u_r: np.ndarray
    a_c: np.ndarray
    b_c: np.ndarray
    a_d: np.ndarray
    b_d: np.ndarray
    dt_s: float
    f_r: np.ndarray

    def dc_gain(self) -> np.ndarray:
        """Steady-state gain dx/du = -A_c^{-1} B_c (12 x 5) of the continuous model."""
        return -np.linalg.solve(self.a_c, self.b_c)


def linearise(model: Any, x_r: Any, u_r: Any, dt_s: float) -> LinearModel:
    """Linearise an NLSS (`lpre_plant.model.nlss.NLSS`, e.g. f_s) at (x_r, u_r) and discretise.

    model must offer `jacobians(x, u) -> (A, B)` and `rhs(x, u)` on numpy arrays.
    """
    x, u = check_reference(x_r, u_r)
    a_c, b_c = model.jacobians(x, u)
    a_c = np.asarray(a_c, dtype=float)
    b_c = np.asarray(b_c, dtype=float)
    if a_c.shape != (N_X, N_X) or b_c.shape != (N_X, N_U):
        raise ControllerError(f"model Jacobians: expected ({N_X}, {N_X}) and ({N_X}, {N_U}), "
                              f"got {a_c.shape} and {b_c.shape}")
    if not (np.all(np.isfinite(a_c)) and np.all(np.isfinite(b_c))):
        raise ControllerError("model Jacobians are not finite at this reference")
    a_d, b_d = zoh(a_c, b_c, dt_s)
    f_r = np.asarray(model.rhs(x, u), dtype=float).ravel()
    return LinearModel(x_r=x, u_r=u, a_c=a_c, b_c=b_c, a_d=a_d, b_d=b_d, dt_s=float(dt_s),
                       f_r=f_r)


def setpoint_rows(scaling: Any, x_r: np.ndarray) -> np.ndarray:
    """Rows c_i (4 x 12) of the tracked quantities y = C x, linear in the flows.

    y_0 = p_CC; y_1 = (mdot_VCO - MR_CC,r mdot_VCH) / mdot_VCO,r and likewise
    for MR_GG (VGO, VGH) and MR_PI ((VCO + VGO) against (VCH + VGH)), with
    dimensional flows [kg/s] and the reference mixture ratios of x_r. So
    y - y_r = C (x - x_r) is zero exactly when p_CC and the three MR are at
    their references, equals the relative MR error (MR - MR_r)/MR_r at the
    reference fuel flow, and stays finite at vanishing flows (MR undefined).
    """
    n = scaling.x_nominal
    mr_cc, mr_gg, mr_pi = (float(v) for v in scaling.mixture_ratios(x_r))
    c = np.zeros((4, N_X))
    c[0, _I_PCC] = 1.0
    m_vco_r = x_r[_I_VCO] * n[_I_VCO]
    c[1, _I_VCO] = n[_I_VCO] / m_vco_r
    c[1, _I_VCH] = -mr_cc * n[_I_VCH] / m_vco_r
    m_vgo_r = x_r[_I_VGO] * n[_I_VGO]
    c[2, _I_VGO] = n[_I_VGO] / m_vgo_r
    c[2, _I_VGH] = -mr_gg * n[_I_VGH] / m_vgo_r
    m_ox_r = m_vco_r + m_vgo_r
    c[3, _I_VCO] = n[_I_VCO] / m_ox_r
    c[3, _I_VGO] = n[_I_VGO] / m_ox_r
    c[3, _I_VCH] = -mr_pi * n[_I_VCH] / m_ox_r
    c[3, _I_VGH] = -mr_pi * n[_I_VGH] / m_ox_r
    return c
