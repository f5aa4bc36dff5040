"""The start sequence (t = 0 to the hand-over) and its seeded dispersions.

The real Vulcain 1 valve schedule, starter burn profile and igniter timing
are not public (engine-data.md), so this is a designed, plausible sequence,
kept here as data: a hydrogen lead through the chamber, the solid-propellant
starter spinning the turbopumps, GG then chamber ignition, and the valves
ramped towards their final angles: the nominal ones by default, or those of
the operating point's open-loop command (`StartSequence.towards`).

The sequence is a program of commands: valve sections against time
(`section_command`) and three discrete commands, fire the starter, the GG
igniter, the chamber igniter (`event_levels`). The controller side's
sequencer (lpre_controller.sequencer) sends them through the graph at every
control step until the hand-over; the plant and the actuator apply what they
receive. What a seed disperses splits the same way: the hardware's part
(valve opening delays, in the servos; ignition delays and the starter's flow
and burn time, in the plant) stays with the hardware, the program is the
same for every engine.

A `Dispersion` is drawn from a seed, so the same seed always gives the same
perturbed hardware (the "random initial conditions" of the seed paper's
continuous phase).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from lpre_plant.errors import ModelError
from lpre_plant.model.scaling import VALVES
from lpre_plant.model.valves import angles_from_sections, nominal_angles, sections_from_angles

__all__ = [
    "StartSequence",
    "Dispersion",
    "EVENT_NAMES",
    "NEVER_S",
    "nominal_sequence",
    "draw_dispersion",
    "CONTINUOUS_PHASE_START_S",
    "CONTINUOUS_PHASE_END_S",
]

CONTINUOUS_PHASE_START_S = 1.5  # seed paper Sec. 2: continuous control from 1.5 s
CONTINUOUS_PHASE_END_S = 3.0  # seed paper Sec. 4: simulations to 3 s
#: The sequence's discrete commands, in the order of /lpre/sequence_events.
EVENT_NAMES = ("starter", "gg_igniter", "cc_igniter")
#: The ignition time of an event not yet commanded: far beyond any run [s].
NEVER_S = 1.0e6
# A command time on the 10 ms grid is compared with a grid time k * tick: half a
# nanosecond absorbs the rounding of k * tick without moving any event.
_EVENT_TOL_S = 1e-9

# Valve command schedule: (time [s], fraction of the final angle) breakpoints,
# linear in between, held after the last one. Design rationale:
#  VCH  hydrogen lead: cracks open at once to chill and purge the chamber
#       circuit with tank-pressure flow, then follows the pump build-up.
#  VGH  opens before VGO so the GG lights fuel-rich (no LOX-rich hot spot).
#  VGO  opens at GG ignition, 0.25 s.
#  VCO  opens after chamber ignition is armed, 0.40 s: LOX last, as usual.
#  VGC  cracks open with the starter so its gas drives the LOX turbine too
#       (and no hot gas stands against a closed valve), then opens with the GG.
# By 1.5 s every valve is at 95-100 % of its nominal angle; the nominal
# open-loop command reaches 100 % at 1.7 s.
_SCHEDULE: dict[str, tuple[tuple[float, float], ...]] = {
    "VCH": ((0.0, 0.0), (0.05, 0.35), (0.5, 0.6), (1.0, 0.9), (1.5, 0.97), (1.7, 1.0)),
    "VCO": ((0.0, 0.0), (0.40, 0.0), (0.55, 0.5), (1.0, 0.85), (1.5, 0.95), (1.7, 1.0)),
    "VGH": ((0.0, 0.0), (0.15, 0.0), (0.30, 0.7), (1.0, 0.95), (1.5, 1.0)),
    "VGO": ((0.0, 0.0), (0.25, 0.0), (0.40, 0.6), (1.0, 0.9), (1.5, 0.97), (1.7, 1.0)),
    "VGC": ((0.0, 0.0), (0.05, 0.2), (0.35, 0.7), (1.0, 0.9), (1.5, 0.95), (1.7, 1.0)),
}


@dataclass(frozen=True)
class StartSequence:
    """Timing and profiles of the discrete start events (seconds, kg/s)."""

    schedule: dict[str, tuple[tuple[float, float], ...]] = field(
        default_factory=lambda: dict(_SCHEDULE)
    )
    # Solid-propellant starter: ignition time, burn time, tail-off, peak flow.
    # 5.4 kg/s of ~1000 K gas (0.45 of the nominal GG flow) for 1.4 s spins the
    # turbopumps up before and while the GG takes over [est]. 6 kg/s spun the
    # trimmed turbopumps (PlantExtras.turbine_efficiency_trim) to 1.14 of
    # nominal at 1.26 s in the nominal start, past the 1.13 bound; the tail-off
    # ends at 1.45 s, just before the continuous phase, and a dispersed burn
    # time can reach into it (the exogenous starter flow of the seed paper).
    starter_ignition_s: float = 0.05
    starter_burn_s: float = 1.40
    starter_rise_s: float = 0.03
    starter_tail_s: float = 0.35
    starter_peak_kg_s: float = 5.4
    # Angles [rad] the schedule's fractions apply to; None: the nominal angles.
    # Seed paper Sec. 4.1: the minimum and maximum open-loop commands come from
    # the preprocessor, so a start towards another point ends at its u_r.
    final_angles: tuple[float, ...] | None = None
    # Pyrotechnic igniters: GG lights when its LOX arrives, chamber likewise.
    gg_ignition_s: float = 0.28
    cc_ignition_s: float = 0.45

    def __post_init__(self) -> None:
        if set(self.schedule) != set(VALVES):
            raise ModelError(f"schedule must name the valves {VALVES}, got {sorted(self.schedule)}")
        for name, pts in self.schedule.items():
            t = np.array([p[0] for p in pts])
            if len(pts) < 2 or np.any(np.diff(t) <= 0.0):
                raise ModelError(f"schedule of {name}: times must increase, got {t}")
        for name in ("starter_burn_s", "starter_rise_s", "starter_tail_s", "starter_peak_kg_s"):
            if getattr(self, name) <= 0.0:
                raise ModelError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.starter_rise_s + self.starter_tail_s >= self.starter_burn_s:
            raise ModelError("starter rise + tail-off must be shorter than the burn")
        if self.final_angles is not None:
            a = np.asarray(self.final_angles, dtype=float)
            if a.shape != (len(VALVES),) or not np.all(np.isfinite(a)) or np.any(a <= 0.0):
                raise ModelError(f"final_angles must be {len(VALVES)} finite angles > 0 [rad], "
                                 f"got {self.final_angles!r}")

    def towards(self, sections) -> StartSequence:
        """The same sequence ramping the valves to the angles of `sections` (5,),
        non-dimensional (u = 1: nominal); sections beyond [0, u_max] raise."""
        u = np.asarray(sections, dtype=float)
        if u.shape != (len(VALVES),):
            raise ModelError(f"expected {len(VALVES)} start sections, got shape {u.shape}")
        if not np.all(np.isfinite(u)) or np.any(u <= 0.0):
            raise ModelError(f"start sections must be finite and > 0, got {u}")
        return replace(self, final_angles=tuple(float(a) for a in angles_from_sections(u)))

    def event_times(self) -> tuple[float, float, float]:
        """When the program fires the starter, the GG igniter and the chamber igniter [s]."""
        return (self.starter_ignition_s, self.gg_ignition_s, self.cc_ignition_s)

    def event_levels(self, t: float) -> np.ndarray:
        """The discrete commands at time t (EVENT_NAMES order): 1.0 once given, else 0.0."""
        return np.array([1.0 if t >= te - _EVENT_TOL_S else 0.0 for te in self.event_times()])

    def section_command(self, t: float) -> np.ndarray:
        """The program's valve section command at time t (non-dimensional, u = 1 nominal)."""
        return sections_from_angles(self.angle_command(t))

    def final(self) -> np.ndarray:
        """The angles the sequence ends at [rad]."""
        return nominal_angles() if self.final_angles is None else np.array(self.final_angles)

    def angle_command(self, t: float) -> np.ndarray:
        """Open-loop valve angle commands [rad] at time t (final angles after the schedule)."""
        frac = np.array(
            [np.interp(t, [p[0] for p in self.schedule[v]], [p[1] for p in self.schedule[v]])
             for v in VALVES]
        )
        return frac * self.final()


@dataclass(frozen=True)
class Dispersion:
    """Relative perturbations of one run (0 = nominal); drawn by `draw_dispersion`."""

    seed: int | None = None
    valve_delay_s: tuple[float, ...] = (0.0,) * 5  # opening delay per valve (servo), >= 0
    starter_flow_scale: float = 1.0
    starter_burn_scale: float = 1.0
    ignition_delay_s: float = 0.0
    pump_head_scale: tuple[float, float] = (1.0, 1.0)  # LH2, LOX head maps
    turbine_efficiency_scale: float = 1.0
    line_loss_scale: float = 1.0
    cstar_efficiency_scale: float = 1.0

    def apply_to_sequence(self, seq: StartSequence) -> StartSequence:
        """The sequence with this engine's starter (flow and burn time scaled): the
        hardware part of the sequence the plant simulates. The program (valve
        schedule, command times) is not touched: the valves' opening delays act in
        the servos (`ValveServo`) and the ignition delays in the plant when the
        commands arrive (`event_delays_s`)."""
        return replace(
            seq,
            starter_peak_kg_s=seq.starter_peak_kg_s * self.starter_flow_scale,
            starter_burn_s=seq.starter_burn_s * self.starter_burn_scale,
        )

    def event_delays_s(self) -> tuple[float, float, float]:
        """The hardware delay from each discrete command to its effect [s] (EVENT_NAMES
        order): the starter lights at its command; both igniters share the ignition
        delay (the same pyrotechnic family and the same LOX-arrival spread)."""
        return (0.0, self.ignition_delay_s, self.ignition_delay_s)


# One-sigma dispersions [est]: valve opening delay 10 ms (half-normal: a delay
# is never negative; the actuator's breakaway and pilot-fill scatter), starter flow 4 %, starter
# burn time 3 %, ignition 5 ms, pump heads 1.5 %, turbine efficiency 2 %,
# line losses 3 %, C* efficiency 0.3 % (manufacturing and propellant-condition
# scatter of the order reported for acceptance-test fleets).
_SIGMA = {
    "valve_delay_s": 0.010,
    "starter_flow_scale": 0.04,
    "starter_burn_scale": 0.03,
    "ignition_delay_s": 0.005,
    "pump_head_scale": 0.015,
    "turbine_efficiency_scale": 0.02,
    "line_loss_scale": 0.03,
    "cstar_efficiency_scale": 0.003,
}


def _pair(values: np.ndarray) -> tuple[float, float]:
    """Two floats from a 2-element array (the pumps' head scales: H2, O2)."""
    first, second = (float(v) for v in values)
    return first, second


def draw_dispersion(seed: int) -> Dispersion:
    """The dispersion of run `seed` (numpy PCG64; same seed, same dispersion)."""
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ModelError(f"seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng(int(seed))
    s = _SIGMA

    def clipped(sigma: float, size=None):
        return np.clip(rng.normal(0.0, sigma, size), -3.0 * sigma, 3.0 * sigma)

    return Dispersion(
        seed=int(seed),
        valve_delay_s=tuple(float(v) for v in np.abs(clipped(s["valve_delay_s"], 5))),
        starter_flow_scale=1.0 + float(clipped(s["starter_flow_scale"])),
        starter_burn_scale=1.0 + float(clipped(s["starter_burn_scale"])),
        ignition_delay_s=float(np.abs(clipped(s["ignition_delay_s"]))),
        pump_head_scale=_pair(1.0 + clipped(s["pump_head_scale"], 2)),
        turbine_efficiency_scale=1.0 + float(clipped(s["turbine_efficiency_scale"])),
        line_loss_scale=1.0 + float(clipped(s["line_loss_scale"])),
        cstar_efficiency_scale=1.0 + float(clipped(s["cstar_efficiency_scale"])),
    )


def nominal_sequence() -> StartSequence:
    """A fresh nominal start sequence."""
    return StartSequence()
