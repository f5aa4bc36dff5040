"""Component equations of the gas-generator cycle, in SI units.

Each function is one physical relation (seed paper Sec. 2; the standard
forms of `shared/reference/engine-data.md`). They take floats or CasADi
symbols, so the same code builds the symbolic NLSS models, the plant and the
numeric calibration. Coefficients come from `parameters.py`.
"""

from __future__ import annotations

import casadi as ca

from lpre_plant.model.smooth import signed_square, smooth_min, smooth_pos, smooth_sqrt

__all__ = [
    "pump_pressure_rise",
    "pump_torque",
    "isentropic_enthalpy_drop",
    "turbine_torque",
    "choked_nozzle_flow",
    "nozzle_flow",
    "line_flow_derivative",
    "quadratic_loss",
    "gas_cavity_isothermal",
    "liquid_cavity",
]


def pump_pressure_rise(rho, omega, q, a, b, c):
    """Pump head map dp = rho (a w^2 + b w Q + c Q^2) [Pa]; w [rad/s], Q [m3/s]."""
    return rho * (a * omega * omega + b * omega * q + c * q * q)


def pump_torque(rho, omega, q, d, e):
    """Pump torque map tau = rho (d w^2 + e w Q) [N m]."""
    return rho * (d * omega * omega + e * omega * q)


def isentropic_enthalpy_drop(cp, t_in, gamma, p_in, p_out, eps_p):
    """Isentropic enthalpy drop across a turbine [J/kg].

    dh = cp T (1 - (p_out/p_in)^((g-1)/g)), with the pressure ratio kept at or
    below 1 so that dh >= 0 while the inlet pressure is still below the exhaust
    pressure (early start-up).
    """
    pr = smooth_min(p_out / smooth_pos(p_in, eps_p), 1.0, 1e-3)
    return cp * t_in * smooth_pos(1.0 - pr ** ((gamma - 1.0) / gamma), 1e-4)


def turbine_torque(mdot, dh, omega, radius, eta_max, nu_opt, eps_dh):
    """Turbine torque [N m] = mdot * eta(nu) * dh / omega, written without 1/omega.

    With c0 = sqrt(2 dh) (spouting velocity), nu = omega r / c0 and the
    parabolic efficiency eta = eta_max (2 x - x^2), x = nu / nu_opt (peak
    eta_max at nu_opt), mdot eta dh / omega = mdot eta_max r (c0/nu_opt -
    omega r / (2 nu_opt^2)): finite at omega = 0 (stall torque) and smooth.
    """
    c0 = smooth_sqrt(2.0 * dh, eps_dh)
    return mdot * eta_max * radius * (c0 / nu_opt - omega * radius / (2.0 * nu_opt * nu_opt))


def choked_nozzle_flow(area, p_in, rt_in, gamma):
    """Choked nozzle flow mdot = Gamma(g) A p / sqrt(RT) [kg/s]."""
    g = gamma
    big_gamma = ca.sqrt(g) * (2.0 / (g + 1.0)) ** ((g + 1.0) / (2.0 * (g - 1.0)))
    return big_gamma * area * p_in / ca.sqrt(rt_in)


def nozzle_flow(area, p_in, rt_in, gamma, p_back, eps_p):
    """Isentropic nozzle flow against a back pressure, subsonic or choked [kg/s].

    mdot = A p_in / sqrt(RT) * sqrt(2g/(g-1) (r^(2/g) - r^((g+1)/g))) with the
    pressure ratio r = p_back/p_in held at the critical ratio once choked.
    The flux function has zero slope at the critical ratio, so the switch is
    C1; the square root is regularised near r = 1 (no flow), and no reverse
    flow is modelled (the nozzles exhaust to a lower pressure).
    """
    g = gamma
    r_crit = (2.0 / (g + 1.0)) ** (g / (g - 1.0))
    p_in_pos = smooth_pos(p_in, eps_p)
    r = p_back / p_in_pos
    r = smooth_min(r, 1.0, 1e-4)
    r = r_crit + smooth_pos(r - r_crit, 1e-4)
    flux2 = 2.0 * g / (g - 1.0) * (r ** (2.0 / g) - r ** ((g + 1.0) / g))
    return area * p_in_pos / ca.sqrt(rt_in) * smooth_sqrt(flux2, 1e-6)


def quadratic_loss(k, mdot, eps_m):
    """Quadratic pressure loss k * mdot |mdot| [Pa], k in Pa/(kg/s)^2."""
    return k * signed_square(mdot, eps_m)


def line_flow_derivative(p_up, p_down, loss, inertance):
    """Line momentum: I dmdot/dt = p_up - p_down - losses, I = sum(L/A) [1/m]."""
    return (p_up - p_down - loss) / inertance


def gas_cavity_isothermal(rt, volume, m_in, m_out):
    """Gas cavity with quasi-steady temperature: dp/dt = RT/V (in - out) [Pa/s]."""
    return rt / volume * (m_in - m_out)


def liquid_cavity(bulk_modulus, rho, volume, m_in, m_out):
    """Liquid cavity: dp/dt = beta/(rho V) (in - out) [Pa/s]."""
    return bulk_modulus / (rho * volume) * (m_in - m_out)
