"""One run's set-up, shared by the SIL nodes and the in-process runner.

A run is a seed (the start-sequence dispersion; negative for the nominal
engine), the sections the start sequence ramps the valves to (the nominal
ones, or the operating point's open-loop command u_r), the continuous-phase
window and the two clocks: the plant/actuator tick and the controller
period. Every node of the graph and the in-process runner derive their
initial conditions from the same `RunConfig` with the same code, so they
start bit-identical at t_start. How the graph advances time is its
`RunMode`, which every node parses from its `mode` parameter with
`parse_run_mode`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from lpre_plant.errors import ModelError, ParameterError
from lpre_plant.model.open_loop_run import PLANT_TICK_S, run_open_loop
from lpre_plant.model.plant import Plant, build_plant
from lpre_plant.model.servo import ValveServo
from lpre_plant.model.start_sequence import (
    CONTINUOUS_PHASE_END_S,
    CONTINUOUS_PHASE_START_S,
    Dispersion,
    StartSequence,
    draw_dispersion,
    nominal_sequence,
)
from lpre_plant.model.valves import sections_from_angles

__all__ = ["RunConfig", "RunMode", "parse_run_mode", "dispersion_for", "base_sequence",
           "sequence_for", "servo_at_start", "plant_at_start", "CONTROL_PERIOD_S",
           "initial_command_sections"]

CONTROL_PERIOD_S = 0.01  # seed paper Sec. 3.2: 10 ms


class RunMode(StrEnum):
    """How the SIL graph advances simulation time (the nodes' parameter `mode`)."""

    LOCKSTEP = "lockstep"  # the plant waits for each tick's valve angles
    REALTIME = "realtime"  # the plant is paced by the wall clock, with the latest angles


def parse_run_mode(value: object) -> RunMode:
    """The RunMode named by `value`; ParameterError (naming `mode`) for any other value."""
    if isinstance(value, RunMode):
        return value
    if isinstance(value, str) and value in RunMode._value2member_map_:
        return RunMode(value)
    choices = " or ".join(repr(m.value) for m in RunMode)
    raise ParameterError(f"parameter mode must be {choices}, got {value!r}")


@dataclass(frozen=True)
class RunConfig:
    """Seed and time grid of one closed-loop run (seconds)."""

    seed: int = -1
    t_start_s: float = CONTINUOUS_PHASE_START_S
    t_end_s: float = CONTINUOUS_PHASE_END_S
    tick_s: float = PLANT_TICK_S
    control_period_s: float = CONTROL_PERIOD_S
    # Sections (5,) the start sequence ends at; None: nominal (u = 1).
    start_sections: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.seed, (int, np.integer)):
            raise ModelError(f"seed must be an integer (negative: nominal), got {self.seed!r}")
        if self.start_sections is not None:
            object.__setattr__(self, "start_sections",
                               tuple(float(v) for v in np.asarray(self.start_sections).ravel()))
            base_sequence(self.start_sections)  # raises on a bad vector
        if not 0.0 <= self.t_start_s < self.t_end_s:
            raise ModelError(f"need 0 <= t_start < t_end, got {self.t_start_s}, {self.t_end_s}")
        if not 0.0 < self.tick_s <= self.control_period_s:
            raise ModelError("need 0 < tick <= control period")
        ratio = self.control_period_s / self.tick_s
        if abs(ratio - round(ratio)) > 1e-9:
            raise ModelError(f"control period {self.control_period_s} s is not a whole number "
                             f"of ticks of {self.tick_s} s")

    @property
    def ticks_per_control(self) -> int:
        return int(round(self.control_period_s / self.tick_s))

    @property
    def n_ticks(self) -> int:
        """Ticks of the continuous phase (t_start to t_end)."""
        return int(round((self.t_end_s - self.t_start_s) / self.tick_s))

    def tick_index(self, t: float) -> int:
        """Index k of the tick at time t = t_start + k tick (nearest)."""
        return int(round((t - self.t_start_s) / self.tick_s))

    def tick_time(self, k: int) -> float:
        """Simulation time of tick k of the continuous phase [s]."""
        return self.t_start_s + k * self.tick_s

    def is_control_tick(self, k: int) -> bool:
        return k % self.ticks_per_control == 0


def dispersion_for(seed: int) -> Dispersion:
    """The run's dispersion: nominal for a negative seed, else drawn from it."""
    return Dispersion() if seed < 0 else draw_dispersion(seed)


def base_sequence(start_sections=None) -> StartSequence:
    """The undispersed start sequence ending at start_sections (None: nominal)."""
    seq = nominal_sequence()
    return seq if start_sections is None else seq.towards(start_sections)


def sequence_for(seed: int, start_sections=None) -> StartSequence:
    """The run's start sequence: dispersed by seed, ending at start_sections."""
    return dispersion_for(seed).apply_to_sequence(base_sequence(start_sections))


def _open_loop_ticks(t_start: float, tick: float) -> int:
    return int(round(t_start / tick))


def servo_at_start(config: RunConfig) -> tuple[ValveServo, np.ndarray]:
    """The valve servos after the open-loop sequence up to t_start, and the last command.

    Replays exactly the servo part of `run_open_loop` (the servo does not depend
    on the plant), so the actuator node starts where the plant's own run left it.
    """
    seq = sequence_for(config.seed, config.start_sections)
    servo = ValveServo()
    t = 0.0
    cmd = seq.angle_command(t)
    for _ in range(_open_loop_ticks(config.t_start_s, config.tick_s)):
        cmd = seq.angle_command(t)
        servo.step(cmd, config.tick_s)
        t += config.tick_s
    return servo, cmd


def initial_command_sections(config: RunConfig) -> np.ndarray:
    """The open-loop command in force just before t_start, as sections: the u_prev
    of a controller's first step (every process computes it the same way)."""
    return sections_from_angles(servo_at_start(config)[1])


def plant_at_start(config: RunConfig) -> tuple[Plant, ValveServo]:
    """Plant and servos at t_start, after the open-loop sequence of the run's seed."""
    plant = build_plant(dispersion=dispersion_for(config.seed),
                        sequence=base_sequence(config.start_sections))
    servo = ValveServo()
    n = _open_loop_ticks(config.t_start_s, config.tick_s)
    if n > 0:
        run_open_loop(plant, n * config.tick_s, servo=servo, dt=config.tick_s)
    plant.t = config.t_start_s  # the continuous phase runs on the exact grid tick_time(k)
    return plant, servo
