"""The run parameters theta of the compiled plant, and the fault channels they carry.

theta is what a run changes in the plant (plant.py): the starter, the plant
dispersions, when the starter and the igniters were lit, and the fault channels
of the plant's faults (faults.py), three entries a channel. It is an input of the
compiled plant, not a constant, so one compiled tick serves every run of an
engine design. This module lays theta out (`RUN_PARAMETER_NAMES`), fills it
from a run (`run_parameters`) and gives the time signals theta defines: the
starter's flow (`starter_flow`) and each fault channel's factor 1 + g s(t)
(`fault_factors_function`), which plant.py multiplies into the quantity the
channel names (PLANT_FAULT_CHANNELS: a turbine's efficiency, a pump's head and
torque, a feed line's fixed loss).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from lpre_plant.model.faults import PLANT_FAULT_CHANNELS, Faults
from lpre_plant.model.start_sequence import NEVER_S, Dispersion, StartSequence

__all__ = ["EVENT_PARAMETER_INDEX", "RUN_PARAMETER_NAMES", "fault_factors_function",
           "run_parameters", "smoothstep", "starter_flow"]


def smoothstep(t, t0, t1):
    """0 before t0, 1 after t1, C1 cubic in between (CasADi)."""
    x = ca.fmin(ca.fmax((t - t0) / (t1 - t0), 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


# The run parameters: what a seed changes in the plant (the starter, the plant
# dispersions) and when the starter and the igniters were lit (NEVER_S until
# their commands arrive). They are inputs of the compiled plant, not constants,
# so one compiled tick serves every run of an engine design.
RUN_PARAMETER_NAMES = (
    "starter_ignition_s", "starter_burn_s", "starter_rise_s", "starter_tail_s",
    "starter_peak_kg_s", "gg_ignition_s", "cc_ignition_s",
    "pump_head_scale_h", "pump_head_scale_o", "line_loss_scale",
    "cstar_efficiency_scale", "turbine_efficiency_scale",
) + tuple(f"{ch}_fault_{part}" for ch in PLANT_FAULT_CHANNELS
          for part in ("t_s", "ramp_s", "gain"))
# The fault channels (faults.py) follow the twelve above, three entries each: onset,
# ramp and gain g of the factor 1 + g s(t) (`fault_factors_function`). Without a fault:
# onset NEVER_S, ramp 0 and g = 0, so the factor is exactly 1 and the run bit-identical
# to one of a plant that has no fault channels.
_FAULT_BASE = 12
# A step (ramp_s = 0) is a C1 ramp this short [s] [est: far below the 0.25 ms
# Rosenbrock substep; a step at a grid time is then taken at that time].
_FAULT_STEP_S = 1e-6


#: Where the ignition time of each discrete command (EVENT_NAMES order) sits in theta.
EVENT_PARAMETER_INDEX = tuple(RUN_PARAMETER_NAMES.index(n) for n in (
    "starter_ignition_s", "gg_ignition_s", "cc_ignition_s"))


def run_parameters(seq: StartSequence, disp: Dispersion,
                   ignition_s: tuple[float, float, float] = (NEVER_S,) * 3,
                   faults: Faults | None = None) -> np.ndarray:
    """The run-parameter vector (RUN_PARAMETER_NAMES order) of a sequence's starter, a
    dispersion, the ignition times (EVENT_NAMES order; default: not lit) and the
    plant's faults (default: none)."""
    gains = {} if faults is None else faults.plant_channel_gains()
    channels = [gains.get(ch, (NEVER_S, 0.0, 0.0)) for ch in PLANT_FAULT_CHANNELS]
    return np.array([
        ignition_s[0], seq.starter_burn_s, seq.starter_rise_s, seq.starter_tail_s,
        seq.starter_peak_kg_s, ignition_s[1], ignition_s[2],
        disp.pump_head_scale[0], disp.pump_head_scale[1], disp.line_loss_scale,
        disp.cstar_efficiency_scale, disp.turbine_efficiency_scale,
        *(v for c in channels for v in c),
    ], dtype=float)


def fault_factors_function() -> ca.Function:
    """CasADi Function (t, theta) -> the factor 1 + g s(t) of each fault channel
    (PLANT_FAULT_CHANNELS order): s a C1 ramp from 0 at the onset to 1 at onset + ramp
    (a step for ramp 0). Exactly 1 with g = 0 (no fault)."""
    t = ca.SX.sym("t")
    th = ca.SX.sym("theta", len(RUN_PARAMETER_NAMES))
    out = []
    for k in range(len(PLANT_FAULT_CHANNELS)):
        i = _FAULT_BASE + 3 * k
        t0, ramp, gain = th[i], th[i + 1], th[i + 2]
        out.append(1.0 + gain * smoothstep(t, t0, t0 + ca.fmax(ramp, _FAULT_STEP_S)))
    return ca.Function("fault_factors", [t, th], [ca.vertcat(*out)])


def starter_flow(t, th):
    """The solid-propellant starter's gas flow [kg/s] at t (CasADi), from theta's
    starter entries: a C1 rise from its ignition, a C1 tail to its burn-out."""
    t0, burn, rise, tail, peak = th[0], th[1], th[2], th[3], th[4]
    t_end = t0 + burn
    up = smoothstep(t, t0, t0 + rise)
    down = 1.0 - smoothstep(t, t_end - tail, t_end)
    return peak * up * down
