"""Non-dimensionalisation: the one place where units meet the models.

States, sections and setpoints of the NLSS models and of every topic are
non-dimensional by the nominal equilibrium of f_c (seed paper Sec. 2): x = 1
and u = 1 are that equilibrium. Time stays in seconds. Mixture ratios are
always computed from dimensional flows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lpre_plant.errors import ModelError

__all__ = [
    "STATE_NAMES",
    "SECTION_NAMES",
    "VALVES",
    "N_X",
    "N_U",
    "Scaling",
    "mixture_ratios",
]

STATE_NAMES = (
    "omega_H",
    "omega_O",
    "p_CC",
    "p_GG",
    "p_LTH",
    "p_VGC",
    "mdot_LTH",
    "mdot_VCH",
    "mdot_VCO",
    "mdot_VGH",
    "mdot_VGO",
    "mdot_VGC",
)
SECTION_NAMES = ("A_VCH", "A_VCO", "A_VGH", "A_VGO", "A_VGC")
VALVES = ("VCH", "VCO", "VGH", "VGO", "VGC")
N_X = len(STATE_NAMES)
N_U = len(SECTION_NAMES)

# indices of the state vector used by the mixture ratios
_I_VCH, _I_VCO, _I_VGH, _I_VGO = 7, 8, 9, 10


@dataclass(frozen=True)
class Scaling:
    """Nominal values that turn dimensional quantities into non-dimensional ones."""

    x_nominal: np.ndarray  # (12,) SI units: rad/s, Pa, kg/s
    area_nominal_m2: np.ndarray  # (5,) valve effective areas at u = 1

    def __post_init__(self) -> None:
        x = np.asarray(self.x_nominal, dtype=float)
        a = np.asarray(self.area_nominal_m2, dtype=float)
        if x.shape != (N_X,) or a.shape != (N_U,):
            raise ModelError(
                f"expected nominal shapes ({N_X},) and ({N_U},), got {x.shape}, {a.shape}"
            )
        if np.any(x <= 0) or np.any(a <= 0):
            raise ModelError("nominal values must be positive")
        object.__setattr__(self, "x_nominal", x)
        object.__setattr__(self, "area_nominal_m2", a)

    def state_to_si(self, x):
        """Non-dimensional state (..., 12) to SI units."""
        return np.asarray(x, dtype=float) * self.x_nominal

    def state_from_si(self, x_si):
        """SI state (..., 12) to non-dimensional."""
        return np.asarray(x_si, dtype=float) / self.x_nominal

    def sections_to_m2(self, u):
        return np.asarray(u, dtype=float) * self.area_nominal_m2

    def sections_from_m2(self, a_m2):
        return np.asarray(a_m2, dtype=float) / self.area_nominal_m2

    @property
    def p_cc_pa(self) -> float:
        return float(self.x_nominal[2])

    def mixture_ratios(self, x):
        """(MR_CC, MR_GG, MR_PI) of non-dimensional state(s) x (..., 12)."""
        return mixture_ratios(self.state_to_si(x))


def mixture_ratios(x_si):
    """(MR_CC, MR_GG, MR_PI) from a dimensional state (..., 12); plain quotients."""
    x_si = np.asarray(x_si, dtype=float)
    m_vch, m_vco = x_si[..., _I_VCH], x_si[..., _I_VCO]
    m_vgh, m_vgo = x_si[..., _I_VGH], x_si[..., _I_VGO]
    with np.errstate(divide="ignore", invalid="ignore"):
        mr_cc = m_vco / m_vch
        mr_gg = m_vgo / m_vgh
        mr_pi = (m_vco + m_vgo) / (m_vch + m_vgh)
    return mr_cc, mr_gg, mr_pi
