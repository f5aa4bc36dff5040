"""The complex and simplified nonlinear state-space models f_c and f_s.

Both have exactly the 12 states and 5 section inputs of the seed paper
(Sec. 2, DESIGN.md), built symbolically with CasADi from `components.py`, and
are non-dimensional by the nominal equilibrium of f_c: f_c(1, 1) = 0.

* f_c: cavity temperatures, R, c_p, gamma and C* are functions of the
  mixture ratio of the flows feeding each cavity (quasi-steady temperatures).
* f_s: f_c with constant thermodynamic properties at the nominal point, and
  the turbines' isentropic enthalpy drops frozen at their nominal pressure
  ratios. The controller linearises f_s exactly at any reference.

States (SI inside, non-dimensional outside): omega_H, omega_O, p_CC, p_GG,
p_LTH, p_VGC, mdot_LTH, mdot_VCH, mdot_VCO, mdot_VGH, mdot_VGO, mdot_VGC.
Inputs: non-dimensional valve sections A_VCH, A_VCO, A_VGH, A_VGO, A_VGC.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from lpre_plant.errors import ModelError
from lpre_plant.model import components as cmp
from lpre_plant.model import thermo
from lpre_plant.model.parameters import Engine, build_engine
from lpre_plant.model.scaling import N_U, N_X, VALVES, Scaling
from lpre_plant.model.smooth import safe_ratio, smooth_pos

__all__ = ["NLSS", "build_fc", "build_fs", "engine_scaling", "rhs_si"]


def engine_scaling(engine: Engine) -> Scaling:
    """The Scaling of an engine: its nominal f_c equilibrium and valve areas."""
    areas = np.array([engine.cal.valve_area_nominal_m2[v] for v in VALVES])
    return Scaling(x_nominal=engine.cal.x_nominal, area_nominal_m2=areas)


def rhs_si(engine: Engine, x, u, simplified: bool):
    """Right-hand side dx/dt in SI units of f_c (or f_s when simplified).

    x: 12 SI states (CasADi SX/MX or numbers); u: 5 non-dimensional sections.
    Returns a CasADi column of 12 derivatives.
    """
    d, cal, reg = engine.design, engine.cal, engine.design.reg
    w_h, w_o, p_cc, p_gg, p_lth, p_vgc = (x[i] for i in range(6))
    m_lth, m_vch, m_vco, m_vgh, m_vgo, m_vgc = (x[i] for i in range(6, 12))
    u_vch, u_vco, u_vgh, u_vgo, u_vgc = (u[i] for i in range(5))

    if simplified:
        rt_cc = cal.rt_cc_j_kg
        cstar = cal.cstar_m_s
        rt_gg = cal.rt_gg_j_kg
        gamma_gg = cal.gamma_gg
    else:
        mr_cc = safe_ratio(m_vco, m_vch, reg.ratio_kg_s)
        mr_gg = safe_ratio(m_vgo, m_vgh, reg.ratio_kg_s)
        rt_cc = thermo.chamber_rt(mr_cc)
        cstar = thermo.cstar(mr_cc)
        rt_gg = thermo.gg_gas_constant(mr_gg) * thermo.gg_temperature(mr_gg)
        gamma_gg = thermo.gg_gamma(mr_gg)
        cp_gg = thermo.gg_cp(mr_gg)
        t_gg = thermo.gg_temperature(mr_gg)

    # Pumps: outlet pressure from the head map (no outlet cavity in f_c).
    q_h = (m_vch + m_vgh) / d.rho_h_kg_m3
    q_o = (m_vco + m_vgo) / d.rho_o_kg_m3
    a_h, b_h, c_h, d_h, e_h = cal.pump_h_coeffs
    a_o, b_o, c_o, d_o, e_o = cal.pump_o_coeffs
    p_out_h = d.p_tank_h_pa + cmp.pump_pressure_rise(d.rho_h_kg_m3, w_h, q_h, a_h, b_h, c_h)
    p_out_o = d.p_tank_o_pa + cmp.pump_pressure_rise(d.rho_o_kg_m3, w_o, q_o, a_o, b_o, c_o)
    tau_ph = cmp.pump_torque(d.rho_h_kg_m3, w_h, q_h, d_h, e_h)
    tau_po = cmp.pump_torque(d.rho_o_kg_m3, w_o, q_o, d_o, e_o)

    # Turbines: choked nozzles from the inlet cavities, fixed exhaust pressure.
    m_th = cmp.choked_nozzle_flow(cal.turbine_area_h_m2, p_lth, rt_gg, gamma_gg)
    m_to = cmp.choked_nozzle_flow(cal.turbine_area_o_m2, p_vgc, rt_gg, gamma_gg)
    if simplified:
        dh_h, dh_o = cal.dh_h_j_kg, cal.dh_o_j_kg
    else:
        dh_h = cmp.isentropic_enthalpy_drop(
            cp_gg, t_gg, gamma_gg, p_lth, d.p_exhaust_pa, reg.pressure_pa
        )
        dh_o = cmp.isentropic_enthalpy_drop(
            cp_gg, t_gg, gamma_gg, p_vgc, d.p_exhaust_pa, reg.pressure_pa
        )
    tau_th = cmp.turbine_torque(
        m_th, dh_h, w_h, d.turbine_radius_h_m, cal.turbine_eta_max, d.turbine_nu_opt,
        reg.enthalpy_j_kg,
    )
    tau_to = cmp.turbine_torque(
        m_to, dh_o, w_o, d.turbine_radius_o_m, cal.turbine_eta_max, d.turbine_nu_opt,
        reg.enthalpy_j_kg,
    )

    # Throat: choked, mdot = p A_t / C*.
    m_throat = p_cc * cal.throat_area_m2 / cstar

    def valve_k(name, u_valve):
        return cal.k_valve[name] / (u_valve * u_valve + reg.section**2) + cal.k_fixed[name]

    eps_m = reg.mdot_kg_s
    loss_vch = cmp.quadratic_loss(valve_k("VCH", u_vch), m_vch, eps_m)
    loss_vco = cmp.quadratic_loss(valve_k("VCO", u_vco), m_vco, eps_m)
    loss_vgh = cmp.quadratic_loss(valve_k("VGH", u_vgh), m_vgh, eps_m)
    loss_vgo = cmp.quadratic_loss(valve_k("VGO", u_vgo), m_vgo, eps_m)
    inv_rho_gg = rt_gg / smooth_pos(p_gg, reg.pressure_pa)
    loss_lth = cmp.quadratic_loss(cal.k_gas_lth * inv_rho_gg, m_lth, eps_m)
    loss_vgc = cmp.quadratic_loss(
        cal.k_gas_vgc * inv_rho_gg / (u_vgc * u_vgc + reg.section**2), m_vgc, eps_m
    )

    dx = [
        (tau_th - tau_ph) / d.inertia_h_kg_m2,
        (tau_to - tau_po) / d.inertia_o_kg_m2,
        cmp.gas_cavity_isothermal(rt_cc, d.volume_cc_m3, m_vch + m_vco, m_throat),
        cmp.gas_cavity_isothermal(rt_gg, d.volume_gg_m3, m_vgh + m_vgo, m_lth + m_vgc),
        cmp.gas_cavity_isothermal(rt_gg, d.volume_lth_m3, m_lth, m_th),
        cmp.gas_cavity_isothermal(rt_gg, d.volume_vgc_m3, m_vgc, m_to),
        cmp.line_flow_derivative(p_gg, p_lth, loss_lth, d.inertance_lth_1_m),
        cmp.line_flow_derivative(p_out_h, p_cc, loss_vch, d.inertance_vch_1_m),
        cmp.line_flow_derivative(p_out_o, p_cc, loss_vco, d.inertance_vco_1_m),
        cmp.line_flow_derivative(p_out_h, p_gg, loss_vgh, d.inertance_vgh_1_m),
        cmp.line_flow_derivative(p_out_o, p_gg, loss_vgo, d.inertance_vgo_1_m),
        cmp.line_flow_derivative(p_gg, p_vgc, loss_vgc, d.inertance_vgc_1_m),
    ]
    return ca.vertcat(*dx)


@dataclass(frozen=True)
class NLSS:
    """A non-dimensional state-space model dx/dt = f(x, u) with exact Jacobians.

    `f` and `jac` are CasADi Functions (x[12], u[5]) -> dx[12] and -> (A, B);
    `rhs` and `jacobians` evaluate them on numpy arrays.
    """

    name: str
    f: ca.Function
    jac: ca.Function
    scaling: Scaling
    engine: Engine

    def rhs(self, x, u) -> np.ndarray:
        x, u = _check_xu(x, u)
        return np.asarray(self.f(x, u)).ravel()

    def jacobians(self, x, u) -> tuple[np.ndarray, np.ndarray]:
        x, u = _check_xu(x, u)
        a, b = self.jac(x, u)
        return np.asarray(a), np.asarray(b)


def _check_xu(x, u):
    x = np.asarray(x, dtype=float).ravel()
    u = np.asarray(u, dtype=float).ravel()
    if x.shape != (N_X,):
        raise ModelError(f"expected a state of {N_X} elements, got {x.size}")
    if u.shape != (N_U,):
        raise ModelError(f"expected {N_U} valve sections, got {u.size}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
        raise ModelError("state and sections must be finite")
    return x, u


def _build(engine: Engine | None, simplified: bool, name: str) -> NLSS:
    engine = build_engine() if engine is None else engine
    scaling = engine_scaling(engine)
    xn = ca.SX.sym("x", N_X)
    u = ca.SX.sym("u", N_U)
    x_si = xn * ca.DM(scaling.x_nominal)
    dx = rhs_si(engine, x_si, u, simplified) / ca.DM(scaling.x_nominal)
    f = ca.Function(name, [xn, u], [dx], ["x", "u"], ["dx"])
    jac = ca.Function(
        f"{name}_jac", [xn, u], [ca.jacobian(dx, xn), ca.jacobian(dx, u)], ["x", "u"], ["A", "B"]
    )
    return NLSS(name=name, f=f, jac=jac, scaling=scaling, engine=engine)


def build_fc(engine: Engine | None = None) -> NLSS:
    """The complex NLSS f_c (MR-dependent properties), non-dimensional."""
    return _build(engine, simplified=False, name="f_c")


def build_fs(engine: Engine | None = None) -> NLSS:
    """The simplified NLSS f_s (constant properties), non-dimensional."""
    return _build(engine, simplified=True, name="f_s")
