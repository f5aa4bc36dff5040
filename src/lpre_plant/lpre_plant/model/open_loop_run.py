"""Open-loop runs of the plant: the start sequence and the nominal command.

`run_open_loop` wires the sequence's angle commands through the valve servos
into the plant, tick by tick, the same loop the SIL graph runs across
processes. It is what the tests, the model report and the dispersion
generator use to produce the state at the start of the continuous phase.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lpre_plant.errors import ModelError
from lpre_plant.model.plant import Plant
from lpre_plant.model.servo import ValveServo
from lpre_plant.model.valves import sections_from_angles

__all__ = ["OpenLoopRun", "run_open_loop", "PLANT_TICK_S"]

PLANT_TICK_S = 1e-3  # plant and actuator tick (DESIGN.md: finer than the 10 ms control)


@dataclass(frozen=True)
class OpenLoopRun:
    """Samples of an open-loop run, one per tick (end of tick)."""

    t: np.ndarray  # (N,) [s]
    plant_state: np.ndarray  # (N, 22) SI
    x: np.ndarray  # (N, 12) measured, non-dimensional
    alpha: np.ndarray  # (N, 5) actual angles [rad] held during the tick
    u: np.ndarray  # (N, 5) sections of those angles, non-dimensional


def run_open_loop(
    plant: Plant,
    t_end: float,
    servo: ValveServo | None = None,
    dt: float = PLANT_TICK_S,
) -> OpenLoopRun:
    """Run the plant under the sequence's open-loop commands from plant.t to t_end."""
    if not t_end > plant.t:
        raise ModelError(f"t_end {t_end} must be after the plant time {plant.t}")
    servo = ValveServo() if servo is None else servo
    n = int(round((t_end - plant.t) / dt))
    ts, xs, als = np.empty(n), np.empty((n, len(plant.state))), np.empty((n, 5))
    for k in range(n):
        alpha = servo.step(plant.sequence.angle_command(plant.t), dt)
        plant.step(alpha, dt)
        ts[k], xs[k], als[k] = plant.t, plant.state, alpha
    return OpenLoopRun(t=ts, plant_state=xs, x=plant.measured_state(xs), alpha=als,
                       u=sections_from_angles(als))
