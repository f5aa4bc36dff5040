"""The start sequencer: the controller side's program from the start command to the hand-over.

From t = 0 until the run's `handover_s` the sequencer, not the closed-loop
controller, commands the engine: at every control instant it sends the start
sequence's valve sections (`StartSequence.section_command`, through the
conversion and the actuator like every command) and its discrete commands,
fire the starter, the GG igniter and the chamber igniter
(`StartSequence.event_levels`, on /lpre/sequence_events in the graph). At the
hand-over the closed-loop controller takes over from the sequencer's last
command (`Controller.hand_over`); the discrete commands stay given.

The program is the undispersed one of the run (`base_sequence`, ramping the
valves to the run's start sections): what a seed disperses is hardware, and
the plant and the actuator apply it to what they receive. The controller node
and the in-process runner use this class alike, so both send the same
commands at the same instants.

    seq = StartSequencer(config)
    if seq.commands(t):                      # before the hand-over
        u, events = seq.sections(t), seq.events(t)
"""

from __future__ import annotations

import numpy as np

from lpre_plant.model.run_config import RunConfig, base_sequence
from lpre_plant.model.start_sequence import EVENT_NAMES

__all__ = ["StartSequencer", "EVENT_NAMES"]


class StartSequencer:
    """The start sequence's commands of one run, and when the closed loop takes over."""

    def __init__(self, config: RunConfig) -> None:
        self.config = config
        self.sequence = base_sequence(config.start_sections)
        self.handover_s = config.handover_s

    def commands(self, t: float) -> bool:
        """Whether the sequencer commands at control instant t (before the hand-over)."""
        return self.config.in_sequence(t)

    def is_handover(self, t: float) -> bool:
        """Whether control instant t is the hand-over (the closed loop's first step)."""
        return not self.commands(t) and self.commands(t - self.config.control_period_s)

    def sections(self, t: float) -> np.ndarray:
        """The valve section command at control instant t (non-dimensional)."""
        return self.sequence.section_command(t)

    def events(self, t: float) -> np.ndarray:
        """The discrete commands at t (EVENT_NAMES order; 1 once given, else 0)."""
        return self.sequence.event_levels(t)

    def last_command(self) -> np.ndarray:
        """The sections the sequencer sends at its last instant before the hand-over:
        the command the closed loop takes over from."""
        cfg = self.config
        k = int(round(self.handover_s / cfg.tick_s)) - cfg.ticks_per_control
        return self.sections(k * cfg.tick_s)  # the instant on the tick grid, as sent
