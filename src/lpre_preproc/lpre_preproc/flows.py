"""Closed-form part of the preprocessor: the four valve flows from the setpoint.

Seed paper Sec. 3.1, first step. The chamber is choked at equilibrium, so
its feed equals the throat flow mdot_CC = p_CC A_t / C*(MR_CC); MR_CC splits
it into mdot_VCH and mdot_VCO. MR_GG and MR_PI then fix the GG flows: with
g = mdot_VGH, (mdot_VCO + MR_GG g) / (mdot_VCH + g) = MR_PI gives
g = (mdot_VCO - MR_PI mdot_VCH) / (MR_PI - MR_GG), positive only when MR_PI
lies strictly between MR_GG and MR_CC.

f_c evaluates C* at the regularised ratio `lpre_plant.model.smooth.safe_ratio`
of the flows, not at the plain quotient. The two differ by eps^2/(2 m^2),
about 1e-13 relative here; `chamber_flows_kg_s` still evaluates C* at the
regularised ratio of its own flows (one fixed-point pass), so the throat
balance dp_CC/dt = 0 holds to round-off and the plain quotient equals the
request exactly.
"""

from __future__ import annotations

import numpy as np

from lpre_plant.model import thermo
from lpre_plant.model.nlss import NLSS
from lpre_plant.model.smooth import safe_ratio
from lpre_preproc.errors import InfeasibleSetpoint
from lpre_preproc.setpoint import Setpoint

__all__ = [
    "FIXED_STATE_INDEX",
    "chamber_flows_kg_s",
    "fixed_states",
    "gg_flow_share",
    "gg_flows_kg_s",
    "mr_pi_for_gg_share",
]

#: States fixed by the setpoint: p_CC, mdot_VCH, mdot_VCO, mdot_VGH, mdot_VGO.
FIXED_STATE_INDEX: tuple[int, ...] = (2, 7, 8, 9, 10)


def chamber_flows_kg_s(
    p_cc_pa: float, mr_cc: float, throat_area_m2: float, eps_ratio_kg_s: float
) -> tuple[float, float]:
    """(mdot_VCH, mdot_VCO) [kg/s] feeding a choked chamber at p_CC [Pa] and MR_CC."""

    def split(cstar_m_s: float) -> tuple[float, float]:
        m_cc = p_cc_pa * throat_area_m2 / cstar_m_s
        m_vch = m_cc / (1.0 + mr_cc)
        return m_vch, m_vch * mr_cc

    m_vch, m_vco = split(float(thermo.cstar(mr_cc)))
    mr_model = float(safe_ratio(m_vco, m_vch, eps_ratio_kg_s))
    return split(float(thermo.cstar(mr_model)))


def gg_flows_kg_s(m_vch: float, m_vco: float, mr_pi: float, mr_gg: float) -> tuple[float, float]:
    """(mdot_VGH, mdot_VGO) [kg/s] that give the engine MR_PI and the GG MR_GG.

    Raises InfeasibleSetpoint when MR_PI is not strictly between MR_GG and
    MR_CC = m_vco / m_vch, i.e. when the GG flows would not be positive.
    """
    mr_cc = m_vco / m_vch
    if not (mr_gg < mr_pi < mr_cc):
        raise InfeasibleSetpoint(
            f"MR_PI_r {mr_pi:.6g} must lie strictly between MR_GG_r {mr_gg:.6g} and "
            f"MR_CC_r {mr_cc:.6g}: otherwise the gas-generator flows are not positive"
        )
    m_vgh = (m_vco - mr_pi * m_vch) / (mr_pi - mr_gg)
    return m_vgh, mr_gg * m_vgh


def fixed_states(setpoint: Setpoint, model: NLSS) -> np.ndarray:
    """The five states fixed by the setpoint, non-dimensional, in FIXED_STATE_INDEX order."""
    x_nom = model.scaling.x_nominal
    eng = model.engine
    p_cc_pa = setpoint.p_cc_r * x_nom[2]
    m_vch, m_vco = chamber_flows_kg_s(
        p_cc_pa, setpoint.mr_cc_r, eng.cal.throat_area_m2, eng.design.reg.ratio_kg_s
    )
    m_vgh, m_vgo = gg_flows_kg_s(m_vch, m_vco, setpoint.mr_pi_r, setpoint.mr_gg_r)
    si = np.array([p_cc_pa, m_vch, m_vco, m_vgh, m_vgo])
    return si / x_nom[list(FIXED_STATE_INDEX)]


def gg_flow_share(mr_pi: float, mr_cc: float, mr_gg: float) -> float:
    """GG flow over chamber flow, mdot_GG / mdot_CC, that the three mixture ratios imply.

    From the GG flow above: (MR_CC - MR_PI)(1 + MR_GG) / ((MR_PI - MR_GG)(1 + MR_CC)).
    About 0.050 at the nominal setpoint. It sets the turbine power available,
    so it, rather than MR_PI itself, decides whether an equilibrium exists.
    """
    return (mr_cc - mr_pi) * (1.0 + mr_gg) / ((mr_pi - mr_gg) * (1.0 + mr_cc))


def mr_pi_for_gg_share(share: float, mr_cc: float, mr_gg: float) -> float:
    """The MR_PI that gives the GG flow share `share` = mdot_GG / mdot_CC (inverse of above)."""
    k = share * (1.0 + mr_cc) / (1.0 + mr_gg)
    return (mr_cc + k * mr_gg) / (1.0 + k)
