"""The plant: the "complex simulator" of the engine that the controller never sees.

Built from the same components as f_c (components.py) but genuinely richer
(seed paper Sec. 2, "simulator"; docs/model.md lists every difference):

* pump discharge manifolds with liquid compressibility and pump-passage
  inertance (pump flow and outlet pressure are states);
* internal pump recirculation leakage and bearing/seal friction;
* gas cavities with energy and composition states (R*T and oxidiser mass
  fraction), adiabatic filling (gamma R T / V), instead of MR correlations;
* heat loss of the hot gas to the turbine manifold walls;
* turbine nozzles with a subsonic/choked flow function against an exhaust
  pressure that rises with flow; chamber throat against ambient pressure;
* the solid-propellant starter flow, GG and chamber ignition, each lit when
  its command arrives (`apply_events`) plus the engine's ignition delay;
* valve angles as inputs, through the valve characteristics (valves.py).

22 states, SI units:
  0 omega_H, 1 omega_O [rad/s]; 2 mdot_PH, 3 mdot_PO [kg/s] pump flows;
  4 p_PH, 5 p_PO [Pa] pump outlets; 6 mdot_VCH, 7 mdot_VCO, 8 mdot_VGH,
  9 mdot_VGO [kg/s]; 10 p_CC [Pa], 11 e_CC = (R T)_CC [J/kg], 12 y_CC [-];
  13 p_GG, 14 e_GG, 15 y_GG; 16 mdot_LTH, 17 mdot_VGC [kg/s];
  18 p_LTH, 19 e_LTH, 20 p_VGC, 21 e_VGC.

Integration, per tick with held inputs: by default four steps of the
L-stable Rosenbrock method ROS2 with the exact symbolic Jacobian, compiled to
C by CasADi (method="rosenbrock"); CVODES (adaptive BDF) on request
(method="cvodes"); and `reference_step_function` integrates the same
right-hand side with fixed-step explicit RK4 at 1e-5 s for checking.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from lpre_plant.errors import IntegrationError, ModelError
from lpre_plant.model import components as cmp
from lpre_plant.model import thermo
from lpre_plant.model.faults import PLANT_FAULT_CHANNELS, Faults
from lpre_plant.model.nlss import engine_scaling
from lpre_plant.model.parameters import Engine, build_engine
from lpre_plant.model.run_parameters import (
    EVENT_PARAMETER_INDEX,
    RUN_PARAMETER_NAMES,
    fault_factors_function,
    run_parameters,
    smoothstep,
    starter_flow,
)
from lpre_plant.model.scaling import STATE_NAMES
from lpre_plant.model.smooth import safe_ratio, smooth_pos
from lpre_plant.model.start_sequence import (
    EVENT_NAMES,
    NEVER_S,
    Dispersion,
    StartSequence,
    nominal_sequence,
)
from lpre_plant.model.valves import VALVE_SPECS, section

__all__ = ["PLANT_STATE_NAMES", "Plant", "build_plant", "plant_rhs_function"]

PLANT_STATE_NAMES = (
    "omega_H", "omega_O", "mdot_PH", "mdot_PO", "p_PH", "p_PO",
    "mdot_VCH", "mdot_VCO", "mdot_VGH", "mdot_VGO",
    "p_CC", "e_CC", "y_CC", "p_GG", "e_GG", "y_GG",
    "mdot_LTH", "mdot_VGC", "p_LTH", "e_LTH", "p_VGC", "e_VGC",
)
N_PLANT = len(PLANT_STATE_NAMES)
# Vacuum thrust coefficient [-]: the data sheet's 1140 kN at 110 bar over A_t
# 0.054 m2 [est]; only used for the monitoring output.
_THRUST_COEFFICIENT_VAC = 1.92
# Where each f_c state sits in the plant state (the "measured" state).
_TO_FC = tuple(PLANT_STATE_NAMES.index(n) for n in STATE_NAMES)


@dataclass(frozen=True)
class _PlantCoefficients:
    leak_h: float
    leak_o: float
    friction_h: float
    friction_o: float
    heat_g_lth: float
    heat_g_vgc: float
    e_wall_gg: float


def _plant_coefficients(engine: Engine) -> _PlantCoefficients:
    d, cal, ex = engine.design, engine.cal, engine.extras
    m_del_h = cal.mdot_vch_kg_s + cal.mdot_vgh_kg_s
    m_del_o = cal.mdot_vco_kg_s + cal.mdot_vgo_kg_s
    # leak = C sqrt(p_out - p_tank) with leak = share * pump flow at nominal
    leak_h = ex.leak_share_h / (1 - ex.leak_share_h) * m_del_h / math.sqrt(
        cal.p_pump_out_h_pa - d.p_tank_h_pa)
    leak_o = ex.leak_share_o / (1 - ex.leak_share_o) * m_del_o / math.sqrt(
        cal.p_pump_out_o_pa - d.p_tank_o_pa)
    fr_h = ex.friction_share_h * cal.pump_power_h_w / d.omega_h_rad_s**2
    fr_o = ex.friction_share_o * cal.pump_power_o_w / d.omega_o_rad_s**2
    # Heat loss Q = G (e - e_wall); at steady state m gamma (e_in - e) = (gamma-1) Q
    g = cal.gamma_gg
    e_in = cal.rt_gg_j_kg
    e_cav = (1.0 - ex.manifold_heat_loss_share) * e_in
    e_wall = cal.rt_gg_j_kg / float(thermo.gg_temperature(d.mr_gg)) * ex.wall_temperature_k

    def conductance(m):
        q = m * g * (e_in - e_cav) / (g - 1.0)
        return q / (e_cav - e_wall)

    return _PlantCoefficients(
        leak_h=leak_h, leak_o=leak_o, friction_h=fr_h, friction_o=fr_o,
        heat_g_lth=conductance(cal.mdot_lth_kg_s), heat_g_vgc=conductance(cal.mdot_vgc_kg_s),
        e_wall_gg=e_wall,
    )


def _gas_cavity(volume, p, e, gamma, m_in, e_in, m_out, heat):
    """Adiabatic ideal-gas cavity with heat loss: (dp/dt, de/dt), e = R T.

    dp/dt = (gamma/V)(m_in e_in - m_out e) - (gamma-1) Q / V
    de/dt = (m_in (gamma e_in - e) - (gamma-1)(m_out e + Q)) / M,  M = p V / e.
    """
    mass = p * volume / e
    dp = gamma / volume * (m_in * e_in - m_out * e) - (gamma - 1.0) * heat / volume
    de = (m_in * (gamma * e_in - e) - (gamma - 1.0) * (m_out * e + heat)) / mass
    return dp, de


def plant_rhs_function(engine: Engine) -> ca.Function:
    """CasADi Function (x[22], alpha[5], t, theta) -> dx[22] of the plant, SI units.

    theta: the run parameters (RUN_PARAMETER_NAMES, see `run_parameters`), the fault
    channels' factors taken at t (`fault_factors_function`).
    """
    core = _core_for(engine)
    factors = fault_factors_function()
    x = ca.SX.sym("x", N_PLANT)
    alpha = ca.SX.sym("alpha", 5)
    t = ca.SX.sym("t")
    th = ca.SX.sym("theta", len(RUN_PARAMETER_NAMES))
    dx = core(x, alpha, t, th, factors(t, th))
    return ca.Function("plant_rhs", [x, alpha, t, th], [dx], ["x", "alpha", "t", "theta"], ["dx"])


def _plant_rhs_core(engine: Engine) -> ca.Function:
    """CasADi Function (x, alpha, t, theta, fault factors) -> dx: the plant's equations
    with the fault channels' factors (PLANT_FAULT_CHANNELS order) as an input.

    The compiled tick takes its Jacobian at held factors: a factor's time derivative
    kept out of the Jacobian keeps its sparsity, hence every rounding of the linear
    solves, that of a plant without fault channels (ROS2 keeps its order with an
    approximate Jacobian: it is a W-method, Verwer et al., 1999).
    """
    d, cal, ex, reg = engine.design, engine.cal, engine.extras, engine.design.reg
    co = _plant_coefficients(engine)
    x = ca.SX.sym("x", N_PLANT)
    alpha = ca.SX.sym("alpha", 5)
    t = ca.SX.sym("t")
    th = ca.SX.sym("theta", len(RUN_PARAMETER_NAMES))
    ff = ca.SX.sym("fault_factors", len(PLANT_FAULT_CHANNELS))

    def _fault_factor(channel: str):
        return ff[PLANT_FAULT_CHANNELS.index(channel)]

    (w_h, w_o, m_ph, m_po, p_ph, p_po, m_vch, m_vco, m_vgh, m_vgo,
     p_cc, e_cc, y_cc, p_gg, e_gg, y_gg, m_lth, m_vgc, p_lth, e_lth, p_vgc, e_vgc) = (
        x[i] for i in range(N_PLANT))
    eps_m, eps_p = reg.mdot_kg_s, reg.pressure_pa
    u = [section(spec, alpha[i]) for i, spec in enumerate(VALVE_SPECS)]

    # --- pumps, discharge manifolds, leakage, friction -----------------------
    a_h, b_h, c_h, d_h, e_h = cal.pump_h_coeffs
    a_o, b_o, c_o, d_o, e_o = cal.pump_o_coeffs
    # dispersion x cavitation fault (head and torque fall together: the pump's hydraulic
    # efficiency is taken unchanged by the onset of cavitation [est])
    hs_h = th[7] * _fault_factor("pump_head_h")
    hs_o = th[8] * _fault_factor("pump_head_o")
    q_h, q_o = m_ph / d.rho_h_kg_m3, m_po / d.rho_o_kg_m3
    dp_pump_h = hs_h * cmp.pump_pressure_rise(d.rho_h_kg_m3, w_h, q_h, a_h, b_h, c_h)
    dp_pump_o = hs_o * cmp.pump_pressure_rise(d.rho_o_kg_m3, w_o, q_o, a_o, b_o, c_o)
    tau_ph = hs_h * cmp.pump_torque(d.rho_h_kg_m3, w_h, q_h, d_h, e_h) + co.friction_h * w_h
    tau_po = hs_o * cmp.pump_torque(d.rho_o_kg_m3, w_o, q_o, d_o, e_o) + co.friction_o * w_o
    leak_h = co.leak_h * ca.sqrt(smooth_pos(p_ph - d.p_tank_h_pa, eps_p) + eps_p)
    leak_o = co.leak_o * ca.sqrt(smooth_pos(p_po - d.p_tank_o_pa, eps_p) + eps_p)

    # --- feed lines (same loss law as f_c, dispersed) ------------------------
    ls = th[9]

    def line_loss(name, u_valve, m):
        # a blockage multiplies the fixed part (line, jacket, injector), not the valve's
        k_fixed = cal.k_fixed[name] * _fault_factor(f"line_loss_{name.lower()}")
        k = cal.k_valve[name] / (u_valve * u_valve + reg.section**2) + k_fixed
        return cmp.quadratic_loss(ls * k, m, eps_m)

    # --- ignition and combustion gas ----------------------------------------
    rt_cold = ex.rt_cold_j_kg
    ign_cc = smoothstep(t, th[6], th[6] + ex.ignition_rise_s)
    ign_gg = smoothstep(t, th[5], th[5] + ex.ignition_rise_s)
    eta_cstar = ex.cstar_efficiency * th[10]
    mr_cc_in = safe_ratio(m_vco, m_vch, reg.ratio_kg_s)
    e_cc_in = rt_cold + ign_cc * (eta_cstar**2 * thermo.chamber_rt(mr_cc_in) - rt_cold)
    mr_gg_in = safe_ratio(m_vgo, m_vgh, reg.ratio_kg_s)
    t_gg_ad = ex.gg_temperature_efficiency * thermo.gg_temperature(mr_gg_in)
    e_gg_prop = rt_cold + ign_gg * (thermo.gg_gas_constant(mr_gg_in) * t_gg_ad - rt_cold)
    m_st = starter_flow(t, th)
    e_st = float(thermo.gg_gas_constant(ex.starter_mr)) * ex.starter_temperature_k
    y_st = ex.starter_mr / (1.0 + ex.starter_mr)

    # --- main chamber --------------------------------------------------------
    m_in_cc = smooth_pos(m_vch, eps_m) + smooth_pos(m_vco, eps_m)
    y_in_cc = smooth_pos(m_vco, eps_m) / (m_in_cc + eps_m)
    m_throat = cmp.nozzle_flow(cal.throat_area_m2, p_cc, e_cc, thermo.GAMMA_CC,
                               ex.p_ambient_pa, eps_p)
    dp_cc, de_cc = _gas_cavity(d.volume_cc_m3, p_cc, e_cc, thermo.GAMMA_CC,
                               m_in_cc, e_cc_in, m_throat, 0.0)
    dy_cc = m_in_cc / (p_cc * d.volume_cc_m3 / e_cc) * (y_in_cc - y_cc)

    # --- gas generator -------------------------------------------------------
    m_prop_gg = smooth_pos(m_vgh, eps_m) + smooth_pos(m_vgo, eps_m)
    m_in_gg = m_prop_gg + m_st
    e_in_gg = (m_prop_gg * e_gg_prop + m_st * e_st) / (m_in_gg + eps_m)
    y_in_gg = (smooth_pos(m_vgo, eps_m) + m_st * y_st) / (m_in_gg + eps_m)
    mr_cav = safe_ratio(y_gg, 1.0 - y_gg, 1e-6)
    gamma_gg = thermo.gg_gamma(mr_cav)
    cp_over_r = gamma_gg / (gamma_gg - 1.0)
    m_out_gg = smooth_pos(m_lth, eps_m) + smooth_pos(m_vgc, eps_m)
    dp_gg, de_gg = _gas_cavity(d.volume_gg_m3, p_gg, e_gg, gamma_gg, m_in_gg, e_in_gg,
                               m_out_gg, 0.0)
    dy_gg = m_in_gg / (p_gg * d.volume_gg_m3 / e_gg) * (y_in_gg - y_gg)

    # --- hot-gas lines (density p/(R T) upstream) ----------------------------
    inv_rho = e_gg / smooth_pos(p_gg, eps_p)
    loss_lth = cmp.quadratic_loss(cal.k_gas_lth * inv_rho, m_lth, eps_m)
    loss_vgc = cmp.quadratic_loss(
        cal.k_gas_vgc * inv_rho / (u[4] * u[4] + reg.section**2), m_vgc, eps_m)

    # --- turbine manifolds and turbines --------------------------------------
    p_amb = ex.p_ambient_pa
    eta_t = cal.turbine_eta_max * ex.turbine_efficiency_trim * th[11]

    def turbine(p_in, e_in_cav, area, p_in_nom, radius, omega, heat_g, volume, m_line,
                eta_t):
        p_exh = p_amb + (d.p_exhaust_pa - p_amb) * p_in / p_in_nom
        m_t = cmp.nozzle_flow(area, p_in, e_in_cav, gamma_gg, p_exh, eps_p)
        dh = cmp.isentropic_enthalpy_drop(cp_over_r * e_in_cav, 1.0, gamma_gg, p_in, p_exh,
                                          eps_p)
        tau = cmp.turbine_torque(m_t, dh, omega, radius, eta_t, d.turbine_nu_opt,
                                 reg.enthalpy_j_kg)
        heat = heat_g * (e_in_cav - co.e_wall_gg)
        dp, de = _gas_cavity(volume, p_in, e_in_cav, gamma_gg, smooth_pos(m_line, eps_m),
                             e_gg, m_t, heat)
        return tau, dp, de

    tau_th, dp_lth, de_lth = turbine(p_lth, e_lth, cal.turbine_area_h_m2, d.p_lth_pa,
                                     d.turbine_radius_h_m, w_h, co.heat_g_lth,
                                     d.volume_lth_m3, m_lth,
                                     eta_t * _fault_factor("turbine_efficiency_h"))
    tau_to, dp_vgc, de_vgc = turbine(p_vgc, e_vgc, cal.turbine_area_o_m2, d.p_vgc_pa,
                                     d.turbine_radius_o_m, w_o, co.heat_g_vgc,
                                     d.volume_vgc_m3, m_vgc,
                                     eta_t * _fault_factor("turbine_efficiency_o"))

    pe = engine.extras
    dx = ca.vertcat(
        (tau_th - tau_ph) / d.inertia_h_kg_m2,
        (tau_to - tau_po) / d.inertia_o_kg_m2,
        (d.p_tank_h_pa + dp_pump_h - p_ph) / pe.inertance_pump_h_1_m,
        (d.p_tank_o_pa + dp_pump_o - p_po) / pe.inertance_pump_o_1_m,
        cmp.liquid_cavity(pe.bulk_modulus_h_pa, d.rho_h_kg_m3, pe.volume_pump_out_h_m3,
                          m_ph, leak_h + m_vch + m_vgh),
        cmp.liquid_cavity(pe.bulk_modulus_o_pa, d.rho_o_kg_m3, pe.volume_pump_out_o_m3,
                          m_po, leak_o + m_vco + m_vgo),
        cmp.line_flow_derivative(p_ph, p_cc, line_loss("VCH", u[0], m_vch), d.inertance_vch_1_m),
        cmp.line_flow_derivative(p_po, p_cc, line_loss("VCO", u[1], m_vco), d.inertance_vco_1_m),
        cmp.line_flow_derivative(p_ph, p_gg, line_loss("VGH", u[2], m_vgh), d.inertance_vgh_1_m),
        cmp.line_flow_derivative(p_po, p_gg, line_loss("VGO", u[3], m_vgo), d.inertance_vgo_1_m),
        dp_cc, de_cc, dy_cc,
        dp_gg, de_gg, dy_gg,
        cmp.line_flow_derivative(p_gg, p_lth, loss_lth, d.inertance_lth_1_m),
        cmp.line_flow_derivative(p_gg, p_vgc, loss_vgc, d.inertance_vgc_1_m),
        dp_lth, de_lth, dp_vgc, de_vgc,
    )
    return ca.Function("plant_rhs_core", [x, alpha, t, th, ff], [dx])


def _rosenbrock_tick(core: ca.Function, scale: np.ndarray, dt: float, n: int) -> ca.Function:
    """n steps of the L-stable two-stage Rosenbrock method ROS2 over dt, as one
    Function (z = [x/scale, t], alpha, theta) -> z+.

    Linearly implicit with the exact Jacobian of the (time-augmented, scaled)
    right-hand side: (I - g h J) k1 = f(z), (I - g h J) k2 = f(z + h k1) - 2 k1,
    z+ = z + h (3 k1 + k2) / 2, g = 1 + 1/sqrt(2) (Verwer et al., 1999). The
    linear solves are sparse QR inside the function. `core` is `_plant_rhs_core`:
    f takes the fault factors at its stage's time, J at the step's start, without
    their time derivative (see `_plant_rhs_core`).
    """
    nx, nth, nf = len(scale), core.size1_in(3), core.size1_in(4)
    xs, a, t, th = ca.SX.sym("xs", nx), ca.SX.sym("a", 5), ca.SX.sym("t"), ca.SX.sym("th", nth)
    fac = ca.SX.sym("ff", nf)
    z = ca.vertcat(xs, t)
    fz = ca.vertcat(core(xs * ca.DM(scale), a, t, th, fac) / ca.DM(scale), 1.0)
    f = ca.Function("f", [z, a, th, fac], [fz])
    jac = ca.Function("J", [z, a, th, fac], [ca.jacobian(fz, z)])
    factors = fault_factors_function()
    h, g = dt / n, 1.0 + 1.0 / math.sqrt(2.0)
    zz, aa, tt = ca.MX.sym("z", nx + 1), ca.MX.sym("a", 5), ca.MX.sym("th", nth)
    zk = zz
    for _ in range(n):
        ff1 = factors(zk[nx], tt)
        m = ca.MX.eye(nx + 1) - g * h * jac(zk, aa, tt, ff1)
        k1 = ca.solve(m, f(zk, aa, tt, ff1), "qr")
        z2 = zk + h * k1
        k2 = ca.solve(m, f(z2, aa, tt, factors(z2[nx], tt)) - 2.0 * k1, "qr")
        zk = zk + 1.5 * h * k1 + 0.5 * h * k2
    return ca.Function("plant_tick", [zz, aa, tt], [zk])


def cache_dir() -> Path:
    """Where compiled plant ticks are kept (LPRE_CACHE_DIR, else ~/.cache/lpre-bench)."""
    return Path(os.environ.get("LPRE_CACHE_DIR", Path.home() / ".cache" / "lpre-bench"))


def _compiled(f: ca.Function) -> ca.Function:
    """f as C code compiled once into the cache and loaded; keyed by f's content.

    Falls back to CasADi's virtual machine (slower, same numbers to rounding)
    when no C compiler is available.
    """
    key = hashlib.sha256(f.serialize().encode()).hexdigest()[:20]
    lib = cache_dir() / f"{f.name()}_{key}.so"
    if not lib.exists():
        cc = os.environ.get("CC", "cc")
        if shutil.which(cc) is None:
            return f
        lib.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            src = f.generate(f"{f.name()}_{key}.c", {"with_header": False})
            shutil.move(src, Path(tmp) / src)
            part = Path(tmp) / lib.name
            res = subprocess.run([cc, "-O2", "-fPIC", "-shared", str(Path(tmp) / src), "-o",
                                  str(part), "-lm"], capture_output=True, text=True)
            if res.returncode != 0:
                return f
            os.replace(part, lib)  # atomic: concurrent builders never see half a file
    return ca.external(f.name(), str(lib))


class _BufferedCall:
    """Low-overhead numeric call of a tick Function through its buffers."""

    def __init__(self, f: ca.Function, theta: np.ndarray) -> None:
        self.function = f
        self._z = np.zeros(f.size1_in(0))
        self._a = np.zeros(5)
        self._th = np.array(theta, dtype=float)
        self._out = np.zeros(f.size1_out(0))
        self._buf, self._trigger = f.buffer()
        # casadi's stubs ask for a size and a Buffer; its wrapper takes the array's memoryview
        # alone (numpy arrays are buffers, which the stubs of this numpy do not say).
        self._buf.set_arg(0, memoryview(self._z))  # type: ignore[call-arg, arg-type]
        self._buf.set_arg(1, memoryview(self._a))  # type: ignore[call-arg, arg-type]
        self._buf.set_arg(2, memoryview(self._th))  # type: ignore[call-arg, arg-type]
        self._buf.set_res(0, memoryview(self._out))  # type: ignore[call-arg, arg-type]

    def set_theta(self, theta: np.ndarray) -> None:
        self._th[:] = theta  # in place: the buffer holds this array's memory

    def __call__(self, xs: np.ndarray, alpha: np.ndarray, t: float) -> np.ndarray:
        self._z[:-1] = xs
        self._z[-1] = t
        self._a[:] = alpha
        self._trigger()
        return self._out[:-1].copy()


class _CvodesTick:
    """CVODES (adaptive BDF, exact Jacobian) over one tick; slower, for cross-checks."""

    def __init__(self, rhs: ca.Function, scale: np.ndarray, dt: float, rtol: float,
                 theta: np.ndarray) -> None:
        nx, nth = len(scale), len(theta)
        x, p, tau = ca.SX.sym("xs", nx), ca.SX.sym("p", 6 + nth), ca.SX.sym("tau")
        ode = rhs(x * ca.DM(scale), p[:5], p[5] + tau, p[6:]) / ca.DM(scale)
        self._f = ca.integrator("plant_cvodes", "cvodes",
                                {"x": x, "p": p, "t": tau, "ode": ode}, 0.0, dt,
                                {"abstol": 1e-9, "reltol": rtol, "max_num_steps": 100000})
        self._theta = np.array(theta, dtype=float)

    def set_theta(self, theta: np.ndarray) -> None:
        self._theta[:] = theta

    def __call__(self, xs, alpha, t):
        return np.asarray(self._f(x0=xs, p=np.r_[alpha, t, self._theta])["xf"]).ravel()


# Per-process memo of the plant right-hand side and compiled ticks per engine
# design: every plant of a campaign or a test shares them.
_RHS_MEMO: dict[str, ca.Function] = {}
_CORE_MEMO: dict[str, ca.Function] = {}
_TICK_MEMO: dict[tuple, ca.Function] = {}


def _rhs_for(engine: Engine) -> ca.Function:
    key = repr(engine)  # frozen dataclasses: equal designs, equal repr
    if key not in _RHS_MEMO:
        _RHS_MEMO[key] = plant_rhs_function(engine)
    return _RHS_MEMO[key]


def _core_for(engine: Engine) -> ca.Function:
    key = repr(engine)
    if key not in _CORE_MEMO:
        _CORE_MEMO[key] = _plant_rhs_core(engine)
    return _CORE_MEMO[key]


def _tick_for(engine: Engine, scale, dt: float, n: int, jit: bool):
    key = (repr(engine), round(dt, 12), n, jit)
    if key not in _TICK_MEMO:
        f = _rosenbrock_tick(_core_for(engine), scale, dt, n)
        _TICK_MEMO[key] = _compiled(f) if jit else f
    return _TICK_MEMO[key]


class Plant:
    """The engine simulator, stepped tick by tick with held valve angles.

    `state` is the 22-element SI plant state; `measured_state()` is the
    12-element non-dimensional f_c-ordered state the controller sees (full
    state measurement, as in the seed paper).
    """

    def __init__(
        self,
        engine: Engine | None = None,
        sequence: StartSequence | None = None,
        dispersion: Dispersion | None = None,
        method: str = "rosenbrock",
        substeps: int = 4,
        jit: bool = True,
        rtol: float = 1e-6,
        faults: Faults | None = None,
    ) -> None:
        self.engine = build_engine() if engine is None else engine
        self.dispersion = Dispersion() if dispersion is None else dispersion
        if faults is not None and not isinstance(faults, Faults):
            raise ModelError(f"faults must be a Faults set, got {type(faults).__name__}")
        self.faults = Faults() if faults is None else faults
        base = nominal_sequence() if sequence is None else sequence
        self.sequence = self.dispersion.apply_to_sequence(base)
        self.scaling = engine_scaling(self.engine)
        self.rhs = _rhs_for(self.engine)
        self.theta = run_parameters(self.sequence, self.dispersion, faults=self.faults)
        self._x_scale = self.state_scale()
        if method not in ("rosenbrock", "cvodes"):
            raise ModelError(f"method must be 'rosenbrock' or 'cvodes', got {method!r}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ModelError(f"substeps must be a positive integer, got {substeps!r}")
        self.method, self.substeps, self.jit, self._rtol = method, substeps, jit, rtol
        self._ticks: dict[float, _BufferedCall | _CvodesTick] = {}
        self.reset()

    # -- set-up ---------------------------------------------------------------
    def state_scale(self) -> np.ndarray:
        """Typical magnitude of each plant state (nominal values), for tolerances."""
        c = self.engine.cal
        xn = c.x_nominal
        return np.array([
            xn[0], xn[1], xn[7] + xn[9], xn[8] + xn[10], c.p_pump_out_h_pa, c.p_pump_out_o_pa,
            xn[7], xn[8], xn[9], xn[10], xn[2], c.rt_cc_j_kg, 1.0, xn[3], c.rt_gg_j_kg, 1.0,
            xn[6], xn[11], xn[4], c.rt_gg_j_kg, xn[5], c.rt_gg_j_kg,
        ])

    def initial_state(self) -> np.ndarray:
        """State at the start command: at rest, lines primed, cavities full of air."""
        d, ex = self.engine.design, self.engine.extras
        p_a, e_a, y_a = ex.p_ambient_pa, ex.rt_cold_j_kg, ex.y_ox_air
        x = np.zeros(N_PLANT)
        x[4], x[5] = d.p_tank_h_pa, d.p_tank_o_pa
        x[10:13] = (p_a, e_a, y_a)
        x[13:16] = (p_a, e_a, y_a)
        x[18:20] = (p_a, e_a)
        x[20:22] = (p_a, e_a)
        return x

    def reset(self, t: float = 0.0, state=None) -> None:
        self.t = float(t)
        x = self.initial_state() if state is None else np.asarray(state, dtype=float).copy()
        if x.shape != (N_PLANT,) or not np.all(np.isfinite(x)):
            raise ModelError(f"plant state must be {N_PLANT} finite values")
        self.state = x

    def _tick_function(self, dt: float):
        """The compiled one-tick map (scaled state, t) -> next, for this dt."""
        key = round(dt, 12)
        if key not in self._ticks:
            if self.method == "rosenbrock":
                f = _tick_for(self.engine, self._x_scale, dt, self.substeps, self.jit)
                self._ticks[key] = _BufferedCall(f, self.theta)
            else:
                self._ticks[key] = _CvodesTick(self.rhs, self._x_scale, dt, self._rtol,
                                               self.theta)
        return self._ticks[key]

    # -- the discrete commands ------------------------------------------------
    def ignition_times(self) -> np.ndarray:
        """When the starter, the GG and the chamber were (or will be) lit [s]; NEVER_S
        for those whose command has not arrived (EVENT_NAMES order)."""
        return self.theta[list(EVENT_PARAMETER_INDEX)].copy()

    def apply_events(self, t: float, levels) -> None:
        """Take the sequence's discrete commands at time t (EVENT_NAMES order, 1 = given):
        a command seen for the first time lights its device at t plus this engine's
        delay for it. A command, once given, stays given (no shutdown is modelled)."""
        lv = np.asarray(levels, dtype=float).ravel()
        if lv.shape != (len(EVENT_NAMES),) or not np.all(np.isfinite(lv)):
            raise ModelError(f"expected {len(EVENT_NAMES)} finite event levels "
                             f"({', '.join(EVENT_NAMES)}), got {levels!r}")
        times = self.ignition_times()
        for i, (level, delay) in enumerate(zip(lv, self.event_delays_s(), strict=True)):
            if level >= 0.5 and times[i] >= NEVER_S:
                times[i] = float(t) + delay
        self.set_ignition_times(times)

    def event_delays_s(self) -> tuple[float, float, float]:
        """The delay from each discrete command to its effect [s] (EVENT_NAMES order):
        the dispersion's, plus a gg_ignition_delay fault's extra delay on the GG."""
        starter, gg, cc = self.dispersion.event_delays_s()
        extra = self.faults.gg_extra_delay_s
        return (starter, gg + extra if extra else gg, cc)

    def set_ignition_times(self, times) -> None:
        """Set when the starter, the GG and the chamber light [s] (EVENT_NAMES order;
        NEVER_S: not lit), e.g. to replay another plant's run (`ignition_times`)."""
        tv = np.asarray(times, dtype=float).ravel()
        if tv.shape != (len(EVENT_NAMES),) or not np.all(np.isfinite(tv)):
            raise ModelError(f"expected {len(EVENT_NAMES)} finite ignition times, got {times!r}")
        idx = list(EVENT_PARAMETER_INDEX)
        if np.array_equal(self.theta[idx], tv):
            return
        self.theta[idx] = tv
        for tick in self._ticks.values():
            tick.set_theta(self.theta)

    # -- stepping -------------------------------------------------------------
    def step(self, alpha, dt: float) -> np.ndarray:
        """Advance by dt [s] with the valve angles alpha [rad] held; returns the state."""
        alpha = np.asarray(alpha, dtype=float).ravel()
        if alpha.shape != (5,) or not np.all(np.isfinite(alpha)):
            raise ModelError(f"expected 5 finite valve angles, got {alpha}")
        if not dt > 0.0:
            raise ModelError(f"dt must be > 0 s, got {dt}")
        f = self._tick_function(dt)
        try:
            xs = f(self.state / self._x_scale, alpha, self.t)
        except RuntimeError as err:
            raise IntegrationError(
                f"plant integration failed at t = {self.t:.4f} s: {err}") from err
        x = xs * self._x_scale
        if not np.all(np.isfinite(x)):
            raise IntegrationError(f"plant state became non-finite at t = {self.t:.4f} s")
        self.state = x
        self.t += dt
        return x.copy()

    def measured_state(self, state=None) -> np.ndarray:
        """The 12 f_c-ordered states, non-dimensional (what the controller measures)."""
        x = self.state if state is None else np.asarray(state, dtype=float)
        return x[..., list(_TO_FC)] / self.scaling.x_nominal

    def outputs(self, state=None) -> np.ndarray:
        """Dimensional monitoring values, in graph.contract.OUTPUT_NAMES order.

        p_CC, p_GG [bar]; MR_CC, MR_GG, MR_PI; speeds [rpm]; vacuum thrust [kN]
        estimated as C_F p_CC A_t with C_F = 1.92 (the data-sheet 1140 kN at
        110 bar over A_t 0.054 m2); total, LOX and LH2 flows [kg/s]; GG gas
        temperature [K] from its R T and composition.
        """
        x = self.state if state is None else np.asarray(state, dtype=float)
        m_vch, m_vco, m_vgh, m_vgo = x[6], x[7], x[8], x[9]
        with np.errstate(divide="ignore", invalid="ignore"):
            mr_cc = m_vco / m_vch
            mr_gg = m_vgo / m_vgh
            mr_pi = (m_vco + m_vgo) / (m_vch + m_vgh)
            y = float(np.clip(x[15], 1e-9, 1 - 1e-9))
            t_gg = x[14] / float(thermo.gg_gas_constant(y / (1.0 - y)))
        mr = [v if np.isfinite(v) else 0.0 for v in (mr_cc, mr_gg, mr_pi)]
        return np.array([
            x[10] / 1e5, x[13] / 1e5, *mr, x[0] / (2 * math.pi) * 60, x[1] / (2 * math.pi) * 60,
            _THRUST_COEFFICIENT_VAC * x[10] * self.engine.cal.throat_area_m2 / 1e3,
            m_vch + m_vco + m_vgh + m_vgo, m_vco + m_vgo, m_vch + m_vgh, t_gg,
        ])

    def derivative(self, alpha, state=None, t=None) -> np.ndarray:
        x = self.state if state is None else state
        return np.asarray(self.rhs(x, alpha, self.t if t is None else t, self.theta)).ravel()

    def reference_step_function(self, h: float, n: int) -> ca.Function:
        """n fixed explicit RK4 steps of size h in one CasADi call (the 1e-5 s reference)."""
        x = ca.SX.sym("x", N_PLANT)
        a = ca.SX.sym("a", 5)
        t = ca.SX.sym("t")
        th = ca.DM(self.theta)
        k1 = self.rhs(x, a, t, th)
        k2 = self.rhs(x + 0.5 * h * k1, a, t + 0.5 * h, th)
        k3 = self.rhs(x + 0.5 * h * k2, a, t + 0.5 * h, th)
        k4 = self.rhs(x + h * k3, a, t + h, th)
        xt = ca.vertcat(x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4), t + h)
        one = ca.Function("rk4", [ca.vertcat(x, t), a], [xt])
        return one.mapaccum("rk4_n", n, [0], [0])


def build_plant(
    engine: Engine | None = None,
    dispersion: Dispersion | None = None,
    sequence: StartSequence | None = None,
    faults: Faults | None = None,
) -> Plant:
    """A ready plant at t = 0 (start command), for a dispersion (nominal by default) and
    the run's faults (none by default)."""
    return Plant(engine=engine, sequence=sequence, dispersion=dispersion, faults=faults)

