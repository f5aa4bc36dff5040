"""One run's set-up, shared by the SIL nodes and the in-process runner.

A run is a seed (the engine's dispersion; negative for the nominal engine),
the sections the start sequence ramps the valves to (the nominal ones, or
the operating point's open-loop command u_r), the hand-over instant from the
start sequence to the closed loop, the window simulated [t_start, t_end] and
the two clocks: the plant/actuator tick and the controller period. Time runs
on one grid from the start command, t_k = k tick, whatever t_start is.

A run from t_start = 0 carries the whole start-up through the loop; a run from
a later t_start (at most the hand-over) begins where the start sequence has
brought the engine by then (`plant_at_start`, `servo_at_start`: the sequence's
commands replayed in process, exactly as the graph would have carried them),
so both give the same trajectory from t_start on. Every node of the graph and
the in-process runner derive their initial conditions from the same
`RunConfig` with the same code. How the graph advances time is its `RunMode`,
which every node parses from its `mode` parameter with `parse_run_mode`.

A run may carry faults (`faults`, a `lpre_plant.model.faults.Faults` set,
none by default): `plant_at_start` builds the plant with them and
`servo_at_start` the servos, so every process applies them the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from lpre_plant.errors import ModelError, ParameterError
from lpre_plant.model.faults import Faults, GGIgnitionDelay
from lpre_plant.model.open_loop_run import (
    CONTROL_PERIOD_S,
    PLANT_TICK_S,
    run_open_loop,
)
from lpre_plant.model.plant import Plant, build_plant
from lpre_plant.model.sensors import SensorModel, SensorSpec
from lpre_plant.model.servo import ValveServo
from lpre_plant.model.start_sequence import (
    CONTINUOUS_PHASE_END_S,
    CONTINUOUS_PHASE_START_S,
    Dispersion,
    StartSequence,
    draw_dispersion,
    nominal_sequence,
)
from lpre_plant.model.valves import angles_from_sections

__all__ = ["RunConfig", "RunMode", "parse_run_mode", "dispersion_for", "base_sequence",
           "sequence_for", "servo_at_start", "plant_at_start", "CONTROL_PERIOD_S",
           "initial_command_sections", "HANDOVER_S", "run_start"]

HANDOVER_S = CONTINUOUS_PHASE_START_S  # seed paper Sec. 2: the closed loop from 1.5 s
# How far a time may sit off the tick grid and still be on it [s] (rounding of k tick).
_GRID_TOL_S = 1e-9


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
    """Seed, hand-over and time grid of one closed-loop run (seconds).

    t_start_s: where the simulated window starts (0: the start command; the
    default 1.5 s is the seed paper's continuous window, started from the
    sequence replayed in process); it must not be after handover_s, and both
    sit on the control grid.
    """

    seed: int = -1
    t_start_s: float = CONTINUOUS_PHASE_START_S
    t_end_s: float = CONTINUOUS_PHASE_END_S
    tick_s: float = PLANT_TICK_S
    control_period_s: float = CONTROL_PERIOD_S
    # Sections (5,) the start sequence ends at; None: nominal (u = 1).
    start_sections: tuple[float, ...] | None = None
    handover_s: float = HANDOVER_S
    # Faults of the plant and the actuators (faults.py); none by default.
    faults: Faults = field(default_factory=Faults)
    # What the sensors do to the state the controller receives (sensors.py); ideal by default.
    sensors: SensorSpec = field(default_factory=SensorSpec)

    def __post_init__(self) -> None:
        if not isinstance(self.seed, (int, np.integer)):
            raise ModelError(f"seed must be an integer (negative: nominal), got {self.seed!r}")
        if self.start_sections is not None:
            object.__setattr__(self, "start_sections",
                               tuple(float(v) for v in np.asarray(self.start_sections).ravel()))
            base_sequence(self.start_sections)  # raises on a bad vector
        for name in ("t_start_s", "t_end_s", "tick_s", "control_period_s", "handover_s"):
            value = getattr(self, name)
            if not isinstance(value, (int, float, np.floating)) or not np.isfinite(value):
                raise ModelError(f"{name} must be a finite number of seconds, got {value!r}")
        if not 0.0 <= self.t_start_s < self.t_end_s:
            raise ModelError(f"need 0 <= t_start < t_end, got {self.t_start_s}, {self.t_end_s}")
        if not 0.0 < self.tick_s <= self.control_period_s:
            raise ModelError("need 0 < tick <= control period")
        ratio = self.control_period_s / self.tick_s
        if abs(ratio - round(ratio)) > 1e-9:
            raise ModelError(f"control period {self.control_period_s} s is not a whole number "
                             f"of ticks of {self.tick_s} s")
        for name in ("t_start_s", "handover_s"):
            if not self._on_control_grid(getattr(self, name)):
                raise ModelError(f"{name} = {getattr(self, name)} s is not on the control grid "
                                 f"(a whole number of {self.control_period_s} s periods)")
        self._check_handover()
        self._check_faults()

    def _check_faults(self) -> None:
        """The faults are a Faults set whose times sit on the tick grid before t_end, and
        a late GG ignition still lights the GG before the hand-over."""
        if not isinstance(self.faults, Faults):
            raise ModelError(f"faults must be a Faults set (Faults.from_mapping), got "
                             f"{type(self.faults).__name__}")
        for i, t_s in self.faults.start_times():
            k = round(t_s / self.tick_s)
            if abs(k * self.tick_s - t_s) > _GRID_TOL_S:
                raise ModelError(f"faults[{i}].t_s: {t_s} s is not on the plant tick grid "
                                 f"(a whole number of {self.tick_s} s ticks)")
            if not t_s < self.t_end_s:
                raise ModelError(f"faults[{i}].t_s: {t_s} s is not before the run's end "
                                 f"t_end = {self.t_end_s} s")
        extra = self.faults.gg_extra_delay_s
        if extra:
            i = next(i for i, f in enumerate(self.faults) if isinstance(f, GGIgnitionDelay))
            t_gg = base_sequence(self.start_sections).gg_ignition_s
            lit = t_gg + dispersion_for(int(self.seed)).event_delays_s()[1] + extra
            if not lit < self.handover_s:
                raise ModelError(f"faults[{i}].extra_delay_s: the GG would light at "
                                 f"{lit:.3f} s, not before the hand-over at "
                                 f"{self.handover_s} s")

    def _on_control_grid(self, t: float) -> bool:
        k = round(t / self.control_period_s)
        return abs(k * self.control_period_s - t) <= _GRID_TOL_S

    def _check_handover(self) -> None:
        last_name, last_t = max(zip(("starter", "GG igniter", "chamber igniter"),
                                    base_sequence(self.start_sections).event_times(),
                                    strict=True), key=lambda e: e[1])
        h = self.handover_s
        if not h > last_t:
            raise ModelError(f"handover_s = {h} s is not after the start sequence's last "
                             f"command ({last_name} at {last_t} s): the closed loop takes over "
                             "once the engine is lit")
        if not h < self.t_end_s:
            raise ModelError(f"handover_s = {h} s must be before the run's end t_end = "
                             f"{self.t_end_s} s")
        if self.t_start_s > h:
            raise ModelError(f"t_start = {self.t_start_s} s is after handover_s = {h} s: a "
                             "run starts in the start sequence or at the hand-over")

    @property
    def ticks_per_control(self) -> int:
        return int(round(self.control_period_s / self.tick_s))

    @property
    def first_tick(self) -> int:
        """The grid index of t_start (t_start = first_tick tick)."""
        return int(round(self.t_start_s / self.tick_s))

    @property
    def n_ticks(self) -> int:
        """Ticks of the window (t_start to t_end)."""
        return int(round(self.t_end_s / self.tick_s)) - self.first_tick

    def tick_index(self, t: float) -> int:
        """Index k (from t_start) of the tick at time t (nearest)."""
        return int(round(t / self.tick_s)) - self.first_tick

    def tick_time(self, k: int) -> float:
        """Simulation time of tick k of the window [s]: (first_tick + k) tick."""
        return (self.first_tick + k) * self.tick_s

    def is_control_tick(self, k: int) -> bool:
        return (self.first_tick + k) % self.ticks_per_control == 0

    def in_sequence(self, t: float) -> bool:
        """Whether the start sequence still commands at control instant t (before the
        hand-over)."""
        return t < self.handover_s - _GRID_TOL_S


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


def _last_instant_before(config: RunConfig) -> float | None:
    """The last control instant before t_start (None for t_start = 0)."""
    if config.first_tick == 0:
        return None
    per = config.ticks_per_control
    return ((config.first_tick - 1) // per) * per * config.tick_s


def servo_at_start(config: RunConfig) -> tuple[ValveServo, np.ndarray]:
    """The valve servos at t_start, after the sequence's commands before it, and the
    angle command in force (the sequence's first for t_start = 0).

    Replays exactly the servo part of `run_open_loop` (the servo does not depend
    on the plant), so the actuator node starts where the plant's own run left it.
    """
    seq = base_sequence(config.start_sections)
    servo = _servo_for(config)
    per, dt = config.ticks_per_control, config.tick_s
    cmd = angles_from_sections(seq.section_command(0.0), clamp=True)
    for k in range(config.first_tick):
        if k % per == 0:
            cmd = angles_from_sections(seq.section_command(k * dt), clamp=True)
        servo.step(cmd, dt)
    return servo, cmd


def initial_command_sections(config: RunConfig) -> np.ndarray:
    """The sequence's section command in force just before t_start: the u_prev of the
    controller's first step (every process computes it the same way; at t_start = 0
    the sequence's first command)."""
    seq = base_sequence(config.start_sections)
    t = _last_instant_before(config)
    return seq.section_command(0.0 if t is None else t)


def _servo_for(config: RunConfig) -> ValveServo:
    """Fresh valve servos of the run: its engine's opening delays and its faults."""
    return ValveServo(opening_delay_s=dispersion_for(config.seed).valve_delay_s,
                      faults=config.faults)


def plant_at_start(config: RunConfig) -> tuple[Plant, ValveServo]:
    """Plant and servos at t_start, after the run's start sequence up to it (the
    sequence's commands at every control instant, as the graph carries them)."""
    plant, servo, _ = run_start(config)
    return plant, servo


def run_start(config: RunConfig) -> tuple[Plant, ValveServo, SensorModel]:
    """Plant, servos and sensors at t_start: `plant_at_start`, and the run's sensors
    stepped through every tick before t_start (`SensorModel.measure` once per tick on the
    grid index, in order), so that a run from t_start measures what a run from t = 0
    measures from t_start on (same noise stream, same delay line)."""
    if not isinstance(config.sensors, SensorSpec):
        raise ModelError(f"sensors must be a SensorSpec (SensorSpec.from_mapping), got "
                         f"{type(config.sensors).__name__}")
    plant = build_plant(dispersion=dispersion_for(config.seed),
                        sequence=base_sequence(config.start_sections), faults=config.faults)
    servo = _servo_for(config)
    sensors = SensorModel(config.sensors, config.seed)
    if config.first_tick > 0:
        x0 = plant.measured_state()
        pre = run_open_loop(plant, config.t_start_s, servo=servo, dt=config.tick_s,
                            control_period_s=config.control_period_s)
        for k in range(config.first_tick):  # the state at tick k: before its step
            sensors.measure(k, k * config.tick_s, x0 if k == 0 else pre.x[k - 1])
    plant.t = config.tick_time(0)  # the window runs on the grid tick_time(k)
    return plant, servo, sensors
