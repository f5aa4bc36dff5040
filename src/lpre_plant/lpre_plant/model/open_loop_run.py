"""Open-loop runs of the plant: the start sequence and the nominal command.

`run_open_loop` sends the sequence's commands the way the SIL graph does:
at every 10 ms control instant the section command through the conversion
(`angles_from_sections`) to the valve servos, and the discrete commands to
the plant (`Plant.apply_events`), held over the ticks in between
(`sequence_commands` is that control instant, shared with the in-process
closed loop). It is what the tests, the model report and the run set-up use
to produce the state at the start of a run's window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lpre_plant.errors import ModelError
from lpre_plant.model.plant import Plant
from lpre_plant.model.servo import ValveServo
from lpre_plant.model.start_sequence import StartSequence
from lpre_plant.model.valves import angles_from_sections, sections_from_angles

__all__ = ["OpenLoopRun", "run_open_loop", "sequence_commands", "servo_for", "PLANT_TICK_S",
           "CONTROL_PERIOD_S"]

PLANT_TICK_S = 1e-3  # plant and actuator tick (DESIGN.md: finer than the 10 ms control)
CONTROL_PERIOD_S = 0.01  # seed paper Sec. 3.2: 10 ms


@dataclass(frozen=True)
class OpenLoopRun:
    """Samples of an open-loop run, one per tick (end of tick)."""

    t: np.ndarray  # (N,) [s]
    plant_state: np.ndarray  # (N, 22) SI
    x: np.ndarray  # (N, 12) measured, non-dimensional
    alpha: np.ndarray  # (N, 5) actual angles [rad] held during the tick
    u: np.ndarray  # (N, 5) sections of those angles, non-dimensional


def servo_for(plant: Plant) -> ValveServo:
    """Fresh valve servos with the opening delays of the plant's engine (its dispersion)
    and the run's servo faults."""
    return ValveServo(opening_delay_s=plant.dispersion.valve_delay_s, faults=plant.faults)


def sequence_commands(sequence: StartSequence, plant: Plant, t: float) -> np.ndarray:
    """One control instant t of the start sequence, as the graph carries it: the plant
    takes the discrete commands, the section command goes through the conversion;
    returns the valve angle command [rad] the servos hold until the next instant."""
    plant.apply_events(t, sequence.event_levels(t))
    return angles_from_sections(sequence.section_command(t), clamp=True)


def run_open_loop(
    plant: Plant,
    t_end: float,
    servo: ValveServo | None = None,
    dt: float = PLANT_TICK_S,
    control_period_s: float = CONTROL_PERIOD_S,
) -> OpenLoopRun:
    """Run the plant under the sequence's commands from plant.t to t_end.

    Time runs on the grid t_k = k dt from t = 0 (plant.t must sit on it); the
    commands change at the instants that are whole control periods. The servos
    default to `servo_for(plant)`; pass the same servos again to go on.
    """
    if not t_end > plant.t:
        raise ModelError(f"t_end {t_end} must be after the plant time {plant.t}")
    servo = servo_for(plant) if servo is None else servo
    k0 = int(round(plant.t / dt))
    if abs(k0 * dt - plant.t) > 1e-9:
        raise ModelError(f"the plant time {plant.t} s is not on the tick grid of {dt} s")
    per = int(round(control_period_s / dt))
    n = int(round((t_end - plant.t) / dt))
    ts, xs, als = np.empty(n), np.empty((n, len(plant.state))), np.empty((n, 5))
    # the command in force at the start: the one of the last control instant
    alpha_cmd = sequence_commands(plant.sequence, plant, (k0 // per) * per * dt)
    for k in range(k0, k0 + n):
        t = k * dt
        if k % per == 0:
            alpha_cmd = sequence_commands(plant.sequence, plant, t)
        alpha = servo.step(alpha_cmd, dt)
        plant.t = t
        plant.step(alpha, dt)
        i = k - k0
        ts[i], xs[i], als[i] = plant.t, plant.state, alpha
    return OpenLoopRun(t=ts, plant_state=xs, x=plant.measured_state(xs), alpha=als,
                       u=sections_from_angles(als))
