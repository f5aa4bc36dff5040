"""Thermodynamic property fits of LOX/LH2 combustion gases against mixture ratio.

Two gases matter:

* the fuel-rich gas-generator gas (MR about 1) that drives the turbines;
* the main-chamber gas (MR about 6), seen only through its characteristic
  velocity C* and the product R*T that sets the chamber filling rate.

The fits are valid over the mixture-ratio range the start-up visits and are
clamped smoothly outside it, so that the undefined mixture ratios of the first
instants never produce NaN or a kink.

Sources: `shared/reference/engine-data.md` (GG temperature, R, c_p, gamma at
MR 0.9; C* at MR 6); complete-combustion stoichiometry for the GG gas
composition. Each number is annotated where it is defined.
"""

from __future__ import annotations

import casadi as ca

from lpre_plant.model.smooth import smooth_clip

__all__ = [
    "R_UNIVERSAL_J_KMOL_K",
    "GG_MR_FIT_RANGE",
    "CC_MR_FIT_RANGE",
    "GAMMA_CC",
    "gg_water_mass_fraction",
    "gg_gas_constant",
    "gg_cp",
    "gg_gamma",
    "gg_temperature",
    "cstar",
    "chamber_rt",
    "choked_flow_function",
]

# Universal gas constant [J/(kmol K)] (CODATA).
R_UNIVERSAL_J_KMOL_K = 8314.46
# Molar masses [kg/kmol] (IUPAC).
_M_H2O = 18.015
_M_H2 = 2.016
# Mass of water formed per kg of oxygen burnt with excess hydrogen: 2 H2 + O2
# -> 2 H2O, i.e. 36.03 / 32.00 = 1.126 (stoichiometry).
_WATER_PER_OXYGEN = 2.0 * _M_H2O / 31.998
# Specific heats at ~900 K [J/(kg K)]: H2 14.7 kJ/(kg K), H2O 2.28 kJ/(kg K)
# (JANAF-table values at 900 K, rounded). With the stoichiometric composition
# they give c_p = 8.1 kJ/(kg K) at MR 0.9, the engine-data figure.
_CP_H2 = 14700.0
_CP_H2O = 2280.0

# Range of GG mixture ratio over which the fits are used [-]; outside it the
# MR is clamped (start-up: pure-hydrogen lead gives MR -> 0). 0.3 keeps T_GG
# above ambient temperature, 1.6 is beyond any GG operation (turbine limit).
GG_MR_FIT_RANGE = (0.3, 1.6)
# Main-chamber MR range of the C* fit [-]: 2..9 covers the hydrogen-lead
# ignition transient and LOX-rich excursions (CEA-type C* curves are smooth
# there).
CC_MR_FIT_RANGE = (2.0, 9.0)
# Width of the rounded clamp corners [-].
_MR_CLIP_EPS = 0.05

# Isentropic exponent of main-chamber gas at MR 6 [-]: 1.2, between the
# frozen (~1.22) and equilibrium (~1.14) values of LOX/LH2 products [est].
GAMMA_CC = 1.2

# GG temperature fit [K]: 875 K at MR 0.9 with a slope of 950 K per unit MR
# (engine-data.md: RPA example at MR 0.9 and the quoted slope). Gives 970 K at
# the seed paper's MR_GG = 1.
_T_GG_AT_09_K = 875.0
_T_GG_SLOPE_K = 950.0

# C* fit [m/s]: 2300 m/s at MR 6 (engine-data.md, from p_CC A_t / mdot), slope
# -60 m/s per unit MR and curvature -8 m/s per unit MR^2: the shape of
# CEA-type LOX/LH2 curves at ~100 bar (C* rises towards MR 3-4) [est].
_CSTAR_AT_6_M_S = 2300.0
_CSTAR_SLOPE = -60.0
_CSTAR_CURV = -8.0


def _gg_mr(mr):
    return smooth_clip(mr, GG_MR_FIT_RANGE[0], GG_MR_FIT_RANGE[1], _MR_CLIP_EPS)


def gg_water_mass_fraction(mr):
    """Mass fraction of H2O in fuel-rich products of mixture ratio mr [-].

    All oxygen burns (MR far below the stoichiometric 7.94); the remainder is
    hydrogen.
    """
    mr = _gg_mr(mr)
    return _WATER_PER_OXYGEN * mr / (1.0 + mr)


def gg_gas_constant(mr):
    """Specific gas constant of GG gas [J/(kg K)]; 2170 at MR 0.9."""
    y_w = gg_water_mass_fraction(mr)
    return R_UNIVERSAL_J_KMOL_K * (y_w / _M_H2O + (1.0 - y_w) / _M_H2)


def gg_cp(mr):
    """Specific heat at constant pressure of GG gas [J/(kg K)]; 8.1 k at MR 0.9."""
    y_w = gg_water_mass_fraction(mr)
    return y_w * _CP_H2O + (1.0 - y_w) * _CP_H2


def gg_gamma(mr):
    """Isentropic exponent of GG gas [-]; 1.37 at MR 0.9."""
    cp = gg_cp(mr)
    return cp / (cp - gg_gas_constant(mr))


def gg_temperature(mr):
    """Adiabatic GG combustion temperature [K] (linear fit, clamped MR)."""
    return _T_GG_AT_09_K + _T_GG_SLOPE_K * (_gg_mr(mr) - 0.9)


def cstar(mr):
    """Characteristic velocity of the main chamber [m/s] (quadratic fit)."""
    d = smooth_clip(mr, CC_MR_FIT_RANGE[0], CC_MR_FIT_RANGE[1], _MR_CLIP_EPS) - 6.0
    return _CSTAR_AT_6_M_S + _CSTAR_SLOPE * d + _CSTAR_CURV * d * d


def choked_flow_function(gamma):
    """Gamma(gamma) = sqrt(g) (2/(g+1))^((g+1)/(2(g-1))): mdot = Gamma A p / sqrt(RT)."""
    return ca.sqrt(gamma) * (2.0 / (gamma + 1.0)) ** ((gamma + 1.0) / (2.0 * (gamma - 1.0)))


def chamber_rt(mr):
    """R*T of main-chamber gas [J/kg] consistent with C*: RT = (Gamma C*)^2."""
    return (choked_flow_function(GAMMA_CC) * cstar(mr)) ** 2
