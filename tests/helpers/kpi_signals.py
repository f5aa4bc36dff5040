"""Synthetic runs with known KPIs, for the tests of lpre_plant.evaluation.

`toy_scaling` is a hand-made Scaling whose nominal flows give exactly the
nominal mixture ratios (MR_CC = 6, MR_GG = 1, MR_PI = 5.25), so a state of
ones is on the setpoint; `on_setpoint_run` is such a run (x = 1, u = 1) on a
time grid, for a test to perturb one column with a known effect;
`commanded_run` is a run as a recording gives it, states and commands on
their own time bases.
"""

from __future__ import annotations

import numpy as np

from lpre_plant.evaluation.recorded_run import RunArrays
from lpre_plant.model.scaling import Scaling

__all__ = [
    "DT",
    "I_PCC",
    "I_VCH",
    "I_VCO",
    "I_VGH",
    "I_VGO",
    "I_WH",
    "NOMINAL",
    "commanded_run",
    "on_setpoint_run",
    "toy_scaling",
]

I_WH, I_PCC, I_VCH, I_VCO, I_VGH, I_VGO = 0, 2, 7, 8, 9, 10
NOMINAL = (1.0, 5.25, 6.0, 1.0)  # p_CC_r, MR_PI_r, MR_CC_r, MR_GG_r
DT = 1e-3


def toy_scaling() -> Scaling:
    """flows [kg/s]: MR_CC = 102/17 = 6, MR_GG = 3/3 = 1, MR_PI = 105/20 = 5.25."""
    x_nom = np.ones(12)
    x_nom[[I_VCH, I_VCO, I_VGH, I_VGO]] = [17.0, 102.0, 3.0, 3.0]
    return Scaling(x_nominal=x_nom, area_nominal_m2=np.ones(5))


def on_setpoint_run(t0: float = 1.5, t1: float = 3.0, dt: float = DT):
    """Time grid and an on-setpoint trajectory (x = 1, u = 1) to perturb."""
    t = np.round(np.arange(t0, t1 + dt / 2, dt), 12)
    return t, np.ones((len(t), 12)), np.ones((len(t), 5))


def commanded_run(u_max_until: float = 1.9) -> RunArrays:
    """States every 1 ms from 1.4 s, commands every 10 ms from 1.5 s.

    A_VGC is commanded above its bound (1.507) until u_max_until.
    """
    t_x, x, _ = on_setpoint_run(t0=1.4)
    t_u = np.round(np.arange(1.5, 3.0 + 1e-9, 0.01), 12)
    u = np.ones((len(t_u), 5))
    u[t_u < u_max_until, 4] = 1.6
    return RunArrays(t_x_s=t_x, x=x, t_u_s=t_u, u=u, setpoint=np.array(NOMINAL))
