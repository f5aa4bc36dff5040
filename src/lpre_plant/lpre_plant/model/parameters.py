"""Engine parameters: the design data with their sources, and the calibration.

`EngineDesign` holds what is chosen or quoted (data sheet, estimates of
`shared/reference/engine-data.md`, seed paper). `calibrate()` derives what
must follow from it so that the complex NLSS f_c balances exactly at the
design point: flows, loss coefficients, nozzle and valve areas, pump-map and
turbine coefficients, with turbine power equal to pump power on each shaft.
`PlantExtras` holds the physics that only the plant (the "complex simulator")
has. `nominal_design()` and `nominal_plant_extras()` return fresh objects, so
no caller edits a shared set in place; `dataclasses.replace` makes variants.

Every field carries its unit in its name; [est] marks an estimate by balance
or rule of thumb rather than a quoted figure. docs/model.md tabulates all of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from lpre_plant.errors import ModelError
from lpre_plant.model import components as cmp
from lpre_plant.model import thermo
from lpre_plant.model.smooth import safe_ratio, signed_square, smooth_pos

__all__ = [
    "RPM",
    "EngineDesign",
    "PlantExtras",
    "Regularisation",
    "Calibration",
    "Engine",
    "nominal_design",
    "nominal_plant_extras",
    "calibrate",
    "build_engine",
]

RPM = 2.0 * math.pi / 60.0  # rad/s per rpm


@dataclass(frozen=True)
class Regularisation:
    """Widths of the smooth |.|, max(.,0), sqrt and quotient forms (smooth.py).

    Each is small against the nominal value of its quantity, so the nominal
    equations are unchanged to ~1e-12, and large enough to keep Jacobians
    bounded at zero flow (start of the sequence).
    """

    mdot_kg_s: float = 1e-3  # flows are 5..200 kg/s at nominal
    ratio_kg_s: float = 1e-3  # mixture-ratio denominators
    pressure_pa: float = 1e3  # pressures are 5..160 bar
    section: float = 0.04  # closed-valve leakage section: keeps line stiffness < 2e5 1/s
    enthalpy_j_kg: float = 1.0  # turbine spouting velocity sqrt(2 dh), dh ~ 4 MJ/kg


@dataclass(frozen=True)
class EngineDesign:
    """Design point and sizes of the Vulcain 1 class engine (SI units)."""

    # --- operating point -------------------------------------------------
    # Chamber pressure: 100 bar, one of the data-sheet values (100/105/110 bar);
    # with A_t 0.054 m2 and C* 2300 m/s it gives 247 kg/s in all, inside the
    # quoted 235-255 kg/s.
    p_cc_pa: float = 100e5
    mr_cc: float = 6.0  # seed paper Sec. 4
    mr_gg: float = 1.0  # seed paper Sec. 4
    mr_pi: float = 5.25  # seed paper Sec. 4
    throat_area_m2: float = 0.054  # [est] exit diameter 1.76 m, area ratio 45
    omega_h_rad_s: float = 34000.0 * RPM  # data sheets: 33,500-34,900 rpm
    omega_o_rad_s: float = 13600.0 * RPM  # data sheets: 13,500-13,800 rpm
    # GG at 0.85 p_CC: the successor engine runs 10.1 MPa GG at 11.7 MPa chamber.
    p_gg_pa: float = 85e5
    p_lth_pa: float = 82e5  # [est] 3 bar loss in the short GG -> LH2 turbine duct
    p_vgc_pa: float = 65e5  # [est] VGC throttles the LOX turbine flow by 20 bar
    # [est] turbine exhaust (both turbines): pressure ratios 14.9 (LH2) and 11.8
    # (LOX), inside the 12-18 of the successor-engine cycle example.
    p_exhaust_pa: float = 5.5e5
    p_tank_h_pa: float = 2.0e5  # [est] LH2 tank pressure
    p_tank_o_pa: float = 3.5e5  # [est] LOX tank pressure
    rho_h_kg_m3: float = 71.0  # LH2 density, handbook
    rho_o_kg_m3: float = 1141.0  # LOX density, handbook
    # Pump pressure rises: LH2 160 bar, LOX 130 bar (engine-data [est] ranges).
    # With efficiencies 0.75 they need 11.9 MW and 3.1 MW, the quoted turbine
    # powers (11.9-12 MW and 3.0-3.3 MW).
    dp_pump_h_pa: float = 160e5
    dp_pump_o_pa: float = 130e5
    eta_pump_h: float = 0.75  # engine-data: eta ~ 0.75
    eta_pump_o: float = 0.75
    # --- pump map shape [est], typical of centrifugal pumps -----------------
    # shut-off head 1.15 x nominal; head slope at nominal -0.5 (dp/dp_n per
    # Q/Q_n); shut-off torque 0.6 x nominal torque.
    pump_shutoff_head_ratio: float = 1.15
    pump_head_slope: float = -0.5
    pump_shutoff_torque_ratio: float = 0.6
    # --- turbines [est] ------------------------------------------------------
    # Mean blade radii: blade speeds 427 m/s (LH2) and 285 m/s (LOX), blade-speed
    # ratios 0.15 and 0.11 of the spouting velocity: the low-nu regime of GG
    # turbines. Efficiency peaks at nu = 0.5 (impulse stage).
    turbine_radius_h_m: float = 0.12
    turbine_radius_o_m: float = 0.20
    turbine_nu_opt: float = 0.5
    # --- lines and valves ----------------------------------------------------
    # Share of each feed line's pressure drop taken by its control valve at the
    # nominal opening [est]; the rest is injector, cooling jacket and line. The
    # main valves throttle 60 %: with a fixed MR_PI the GG flow share is fixed,
    # so throttling up to p_CC = 1.2 is only possible by opening them (a
    # balance check in docs/model.md shows 20-45 % leaves no equilibrium).
    valve_drop_share_vch: float = 0.6
    valve_drop_share_vco: float = 0.6
    valve_drop_share_vgh: float = 0.5
    valve_drop_share_vgo: float = 0.5
    # Line inertances I = sum(L/A) [1/m] (engine-data: 250-400 main lines,
    # 100-250 hot-gas line).
    inertance_vch_1_m: float = 350.0
    inertance_vco_1_m: float = 300.0
    inertance_vgh_1_m: float = 400.0
    inertance_vgo_1_m: float = 400.0
    inertance_lth_1_m: float = 150.0
    inertance_vgc_1_m: float = 200.0
    # Cavity volumes [m3]: chamber L* A_t with L* = 0.9 m; GG and turbine
    # manifolds in the 5-30 litre range (time constants 5-13 ms).
    volume_cc_m3: float = 0.9 * 0.054
    volume_gg_m3: float = 0.015
    volume_lth_m3: float = 0.020
    volume_vgc_m3: float = 0.010
    # Turbopump inertias [kg m2] (engine-data 0.2-0.4 and 0.3-0.7): J w^2 / P
    # = 0.29 s (LH2) and 0.32 s (LOX).
    inertia_h_kg_m2: float = 0.30
    inertia_o_kg_m2: float = 0.50
    reg: Regularisation = field(default_factory=Regularisation)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ModelError(f"{f.name} must be finite, got {v!r}")
        positive = [f.name for f in fields(self) if isinstance(getattr(self, f.name), float)]
        for name in positive:
            if getattr(self, name) <= 0.0 and name != "pump_head_slope":
                raise ModelError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not (self.p_exhaust_pa < self.p_vgc_pa < self.p_gg_pa):
            raise ModelError(
                "expected p_exhaust < p_vgc < p_gg, got "
                f"{self.p_exhaust_pa:.3g} / {self.p_vgc_pa:.3g} / {self.p_gg_pa:.3g} Pa"
            )
        if not (self.p_lth_pa < self.p_gg_pa < self.p_cc_pa):
            raise ModelError("expected p_lth < p_gg < p_cc at the design point")
        for share in ("vch", "vco", "vgh", "vgo"):
            v = getattr(self, f"valve_drop_share_{share}")
            if not 0.0 < v < 1.0:
                raise ModelError(f"valve_drop_share_{share} must be in (0, 1), got {v}")


@dataclass(frozen=True)
class PlantExtras:
    """Physics only the plant simulator has (richer than f_c); SI units."""

    # Pump discharge manifolds with liquid compressibility. Bulk moduli lowered
    # from LOX 0.9 GPa / LH2 0.09 GPa for wall compliance (engine-data advice).
    bulk_modulus_h_pa: float = 0.05e9
    bulk_modulus_o_pa: float = 0.5e9
    volume_pump_out_h_m3: float = 0.030  # [est] volute + discharge duct
    volume_pump_out_o_m3: float = 0.020
    # Inertance of suction line + impeller passages [1/m] [est].
    inertance_pump_h_1_m: float = 100.0
    inertance_pump_o_1_m: float = 100.0
    # Internal recirculation (balance piston, bearing coolant) back to the pump
    # inlet, as a share of pump flow at nominal [est: 1-5 % is typical].
    leak_share_h: float = 0.015
    leak_share_o: float = 0.01
    # Bearing and seal friction as a share of nominal pump torque, viscous [est].
    friction_share_h: float = 0.005
    friction_share_o: float = 0.005
    # Heat loss of the hot gas to the turbine manifold walls: temperature drop
    # across each manifold at nominal as a share of GG temperature [est].
    manifold_heat_loss_share: float = 0.015
    wall_temperature_k: float = 300.0  # [est] manifold walls near ambient
    # Exhaust pressure rises with turbine flow through the exhaust ducts:
    # p_exh = p_amb + (p_exh,n - p_amb) * mdot / mdot_n (linear duct law) [est].
    p_ambient_pa: float = 1.01325e5  # sea-level test stand
    # Pre-ignition gas: cold propellant vapour / air [J/kg] (R T of air at 288 K).
    rt_cold_j_kg: float = 287.0 * 288.0
    # Air mass fraction of oxygen, the initial composition of every cavity.
    y_ox_air: float = 0.232
    # Time for the combustion gas to reach its adiabatic state after ignition [s].
    ignition_rise_s: float = 0.02
    # Starter gas: solid-propellant cartridge, taken as GG gas at MR 1 at
    # 1000 K (composition simplification; its products are similar) [est].
    starter_temperature_k: float = 1000.0
    starter_mr: float = 1.0
    # Efficiency of the real combustion versus the C* fit (plant only) [est].
    cstar_efficiency: float = 0.998
    gg_temperature_efficiency: float = 0.995
    # Turbine efficiency trim: the losses above (leakage, friction, heat loss,
    # exhaust back-pressure, combustion efficiencies) would leave the plant
    # 3.3 % low in p_CC under the nominal command. An engine's nominal command
    # is tuned on the engine (seed paper Sec. 4.1: the nominal open loop is
    # "precisely tuned for the standard case"), so the plant's turbine
    # efficiency is raised until the nominal command settles at p_CC = 1:
    # lpre_plant.model.trim.solve_turbine_trim() gives 1.023258 (brentq on p_CC at
    # 5 s of the nominal open-loop run); tests/plant/model/test_trim.py checks it.
    turbine_efficiency_trim: float = 1.023258


@dataclass(frozen=True)
class Calibration:
    """Quantities derived from the design so that f_c balances at nominal."""

    mdot_vch_kg_s: float
    mdot_vco_kg_s: float
    mdot_vgh_kg_s: float
    mdot_vgo_kg_s: float
    mdot_lth_kg_s: float
    mdot_vgc_kg_s: float
    throat_area_m2: float
    p_pump_out_h_pa: float
    p_pump_out_o_pa: float
    pump_h_coeffs: tuple[float, float, float, float, float]  # a, b, c, d, e
    pump_o_coeffs: tuple[float, float, float, float, float]
    pump_power_h_w: float
    pump_power_o_w: float
    turbine_eta_max: float
    turbine_area_h_m2: float
    turbine_area_o_m2: float
    # quadratic-loss coefficients [Pa/(kg/s)^2]: valve at section 1, fixed part
    k_valve: dict[str, float]
    k_fixed: dict[str, float]
    # hot-gas line coefficients k [1/m^4]: loss = k mdot|mdot| RT / p_up
    k_gas_lth: float
    k_gas_vgc: float
    valve_area_nominal_m2: dict[str, float]
    rt_gg_j_kg: float
    cp_gg_j_kg_k: float
    gamma_gg: float
    cstar_m_s: float
    rt_cc_j_kg: float
    dh_h_j_kg: float
    dh_o_j_kg: float
    x_nominal: np.ndarray  # dimensional f_c state at nominal (12,)


@dataclass(frozen=True)
class Engine:
    """A calibrated engine: design, derived calibration and plant extras."""

    design: EngineDesign
    cal: Calibration
    extras: PlantExtras


def nominal_design() -> EngineDesign:
    """A fresh design-point parameter set."""
    return EngineDesign()


def nominal_plant_extras() -> PlantExtras:
    """A fresh set of plant-only parameters."""
    return PlantExtras()


def _pump_coefficients(d: EngineDesign, rho, dp, omega, q, eta):
    head = dp / rho
    s0 = d.pump_shutoff_head_ratio
    slope = d.pump_head_slope
    # psi(phi) = a' + b' phi + c' phi^2 with psi(0)=s0, psi(1)=1, psi'(1)=slope
    c_ = slope - (1.0 - s0)
    b_ = (1.0 - s0) - c_
    a = s0 * head / omega**2
    b = b_ * head / (omega * q)
    c = c_ * head / q**2
    tau = rho * q * head / (eta * omega)
    t0 = d.pump_shutoff_torque_ratio
    dd = t0 * tau / (rho * omega**2)
    e = (1.0 - t0) * tau / (rho * omega * q)
    return (a, b, c, dd, e), tau * omega


def calibrate(d: EngineDesign) -> Calibration:
    """Derive flows, coefficients and areas so f_c balances at the design point."""
    reg = d.reg
    # Chamber flows from p_CC, A_t and C*(MR_CC) (seed paper Sec. 3.1).
    m_cc = d.p_cc_pa * d.throat_area_m2 / thermo.cstar(d.mr_cc)
    m_vch = m_cc / (1.0 + d.mr_cc)
    m_vco = m_cc - m_vch
    # GG flows from MR_PI and MR_GG: (m_vco + MR_GG g)/(m_vch + g) = MR_PI.
    m_vgh = (m_vco - d.mr_pi * m_vch) / (d.mr_pi - d.mr_gg)
    if m_vgh <= 0.0:
        raise ModelError("MR_PI, MR_CC and MR_GG leave no flow for the gas generator")
    m_vgo = d.mr_gg * m_vgh
    m_gg = m_vgh + m_vgo
    # Mixture ratios as the models compute them (regularised quotients), so the
    # calibration balances the very expressions the models evaluate.
    mr_cc = float(safe_ratio(m_vco, m_vch, reg.ratio_kg_s))
    mr_gg = float(safe_ratio(m_vgo, m_vgh, reg.ratio_kg_s))
    cstar = float(thermo.cstar(mr_cc))
    throat = (m_vch + m_vco) * cstar / d.p_cc_pa
    rt_cc = float(thermo.chamber_rt(mr_cc))
    r_gg = float(thermo.gg_gas_constant(mr_gg))
    t_gg = float(thermo.gg_temperature(mr_gg))
    cp_gg = float(thermo.gg_cp(mr_gg))
    g_gg = float(thermo.gg_gamma(mr_gg))
    rt_gg = r_gg * t_gg

    q_h = (m_vch + m_vgh) / d.rho_h_kg_m3
    q_o = (m_vco + m_vgo) / d.rho_o_kg_m3
    coef_h, p_h = _pump_coefficients(
        d, d.rho_h_kg_m3, d.dp_pump_h_pa, d.omega_h_rad_s, q_h, d.eta_pump_h
    )
    coef_o, p_o = _pump_coefficients(
        d, d.rho_o_kg_m3, d.dp_pump_o_pa, d.omega_o_rad_s, q_o, d.eta_pump_o
    )
    p_out_h = d.p_tank_h_pa + float(
        cmp.pump_pressure_rise(d.rho_h_kg_m3, d.omega_h_rad_s, q_h, *coef_h[:3])
    )
    p_out_o = d.p_tank_o_pa + float(
        cmp.pump_pressure_rise(d.rho_o_kg_m3, d.omega_o_rad_s, q_o, *coef_o[:3])
    )
    tau_h = float(cmp.pump_torque(d.rho_h_kg_m3, d.omega_h_rad_s, q_h, *coef_h[3:]))
    tau_o = float(cmp.pump_torque(d.rho_o_kg_m3, d.omega_o_rad_s, q_o, *coef_o[3:]))

    # Turbines: one peak efficiency for both, flows split so each shaft balances.
    dh_h = float(
        cmp.isentropic_enthalpy_drop(
            cp_gg, t_gg, g_gg, d.p_lth_pa, d.p_exhaust_pa, reg.pressure_pa
        )
    )
    dh_o = float(
        cmp.isentropic_enthalpy_drop(
            cp_gg, t_gg, g_gg, d.p_vgc_pa, d.p_exhaust_pa, reg.pressure_pa
        )
    )

    def torque_per_unit(dh, omega, radius):
        return float(
            cmp.turbine_torque(1.0, dh, omega, radius, 1.0, d.turbine_nu_opt, reg.enthalpy_j_kg)
        )

    unit_h = torque_per_unit(dh_h, d.omega_h_rad_s, d.turbine_radius_h_m)
    unit_o = torque_per_unit(dh_o, d.omega_o_rad_s, d.turbine_radius_o_m)
    if unit_h <= 0.0 or unit_o <= 0.0:
        raise ModelError("turbine blade-speed ratio beyond the efficiency curve at nominal")
    eta_max = (tau_h / unit_h + tau_o / unit_o) / m_gg
    if not 0.0 < eta_max < 1.0:
        raise ModelError(f"calibrated turbine peak efficiency {eta_max:.3f} is not in (0, 1)")
    m_th = tau_h / (unit_h * eta_max)
    m_to = m_gg - m_th
    big_g = float(thermo.choked_flow_function(g_gg))
    area_th = m_th * math.sqrt(rt_gg) / (big_g * d.p_lth_pa)
    area_to = m_to * math.sqrt(rt_gg) / (big_g * d.p_vgc_pa)

    def ssq(m):
        return float(signed_square(m, reg.mdot_kg_s))

    drops = {
        "VCH": (p_out_h - d.p_cc_pa, m_vch, d.valve_drop_share_vch),
        "VCO": (p_out_o - d.p_cc_pa, m_vco, d.valve_drop_share_vco),
        "VGH": (p_out_h - d.p_gg_pa, m_vgh, d.valve_drop_share_vgh),
        "VGO": (p_out_o - d.p_gg_pa, m_vgo, d.valve_drop_share_vgo),
    }
    k_valve: dict[str, float] = {}
    k_fixed: dict[str, float] = {}
    for name, (dp, m, share) in drops.items():
        if dp <= 0.0:
            raise ModelError(f"line {name} has no pressure drop at nominal ({dp:.3g} Pa)")
        # valve loss k_v m|m| / (u^2 + eps^2) at u = 1
        k_valve[name] = share * dp * (1.0 + reg.section**2) / ssq(m)
        k_fixed[name] = (1.0 - share) * dp / ssq(m)
    # Hot-gas lines: dp = k mdot|mdot| RT / p_up (density p_up / RT upstream).
    p_gg_reg = float(smooth_pos(d.p_gg_pa, reg.pressure_pa))  # as the models evaluate it
    k_gas_lth = (d.p_gg_pa - d.p_lth_pa) * p_gg_reg / (ssq(m_th) * rt_gg)
    k_gas_vgc = (d.p_gg_pa - d.p_vgc_pa) * p_gg_reg * (1.0 + reg.section**2) / (
        ssq(m_to) * rt_gg
    )
    rho_gg = d.p_gg_pa / rt_gg
    valve_area = {
        "VCH": m_vch / math.sqrt(2.0 * d.rho_h_kg_m3 * drops["VCH"][0] * d.valve_drop_share_vch),
        "VCO": m_vco / math.sqrt(2.0 * d.rho_o_kg_m3 * drops["VCO"][0] * d.valve_drop_share_vco),
        "VGH": m_vgh / math.sqrt(2.0 * d.rho_h_kg_m3 * drops["VGH"][0] * d.valve_drop_share_vgh),
        "VGO": m_vgo / math.sqrt(2.0 * d.rho_o_kg_m3 * drops["VGO"][0] * d.valve_drop_share_vgo),
        "VGC": m_to / math.sqrt(2.0 * rho_gg * (d.p_gg_pa - d.p_vgc_pa)),
    }
    x_nom = np.array(
        [
            d.omega_h_rad_s,
            d.omega_o_rad_s,
            d.p_cc_pa,
            d.p_gg_pa,
            d.p_lth_pa,
            d.p_vgc_pa,
            m_th,
            m_vch,
            m_vco,
            m_vgh,
            m_vgo,
            m_to,
        ]
    )
    return Calibration(
        mdot_vch_kg_s=m_vch,
        mdot_vco_kg_s=m_vco,
        mdot_vgh_kg_s=m_vgh,
        mdot_vgo_kg_s=m_vgo,
        mdot_lth_kg_s=m_th,
        mdot_vgc_kg_s=m_to,
        throat_area_m2=throat,
        p_pump_out_h_pa=p_out_h,
        p_pump_out_o_pa=p_out_o,
        pump_h_coeffs=coef_h,
        pump_o_coeffs=coef_o,
        pump_power_h_w=p_h,
        pump_power_o_w=p_o,
        turbine_eta_max=eta_max,
        turbine_area_h_m2=area_th,
        turbine_area_o_m2=area_to,
        k_valve=k_valve,
        k_fixed=k_fixed,
        k_gas_lth=k_gas_lth,
        k_gas_vgc=k_gas_vgc,
        valve_area_nominal_m2=valve_area,
        rt_gg_j_kg=rt_gg,
        cp_gg_j_kg_k=cp_gg,
        gamma_gg=g_gg,
        cstar_m_s=cstar,
        rt_cc_j_kg=rt_cc,
        dh_h_j_kg=dh_h,
        dh_o_j_kg=dh_o,
        x_nominal=x_nom,
    )


def build_engine(
    design: EngineDesign | None = None, extras: PlantExtras | None = None
) -> Engine:
    """Calibrate a design (nominal by default) and bundle it with plant extras."""
    design = nominal_design() if design is None else design
    extras = nominal_plant_extras() if extras is None else extras
    return Engine(design=design, cal=calibrate(design), extras=extras)
