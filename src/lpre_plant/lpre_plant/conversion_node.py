"""Conversion node: valve sections to angle commands (the inverse characteristics).

/lpre/valve_sections_cmd in, /lpre/valve_angles_cmd out with the same stamp.
Sections slightly outside [0, u_max] are saturated, logged and counted; further out
(admission.SECTION_SLACK) they are dropped. Parameters: `clock_timeout_s`,
`extra_subscribers`, the graph's run parameters (seed, t_start_s, t_end_s, tick_s,
control_period_s, start_sections: the control instants its input is expected at) and
`mode` (lockstep: one command per control instant, in order; realtime: any stamp in
the run's span).

Run: python -m lpre_plant.conversion_node
"""

from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node

from lpre_plant.graph import contract as itf
from lpre_plant.graph.admission import TickSequence
from lpre_plant.graph.node_support import (
    EXIT_OK,
    ClockWatchdog,
    VectorInput,
    WhenMatched,
    declare_extra_subscribers,
    declare_run_config,
    declare_run_mode,
    publish_vector,
    run_node,
    spin_until,
    vector_publisher,
)
from lpre_plant.model.run_config import RunMode
from lpre_plant.model.valves import angles_from_sections, section_max

__all__ = ["ConversionNode", "main"]


class ConversionNode(Node):
    """Section-to-angle conversion block."""

    def __init__(self) -> None:
        super().__init__("lpre_conversion", start_parameter_services=False)
        self.config = declare_run_config(self)  # the control instants its input comes at
        self.mode = declare_run_mode(self)
        self.watchdog = ClockWatchdog(
            self, float(self.declare_parameter("clock_timeout_s", 1.0).value))
        self.pub = vector_publisher(self, itf.TOPIC_ANGLES_CMD)
        self.saturated = 0
        self.sections_in: VectorInput | None = None
        extra = declare_extra_subscribers(self)
        self.ready = WhenMatched(self, [(self.pub, 1 + extra)], self.on_actuator_listening)

    def on_actuator_listening(self) -> None:
        cfg = self.config  # lockstep: one command per control instant, in order
        self.sections_in = VectorInput(
            self, itf.TOPIC_SECTIONS_CMD, self.on_sections, rule=TickSequence(
                cfg.t_start_s, cfg.control_period_s, cfg.t_end_s,
                lockstep=self.mode == RunMode.LOCKSTEP))

    def on_sections(self, t: float, u) -> None:
        u_max = section_max()
        if np.any(u < 0.0) or np.any(u > u_max):
            self.saturated += 1
            self.get_logger().warning(
                f"t = {t:.3f} s: sections {np.round(u, 4)} outside 0..{np.round(u_max, 3)}; "
                f"saturated ({self.saturated} so far)")
        publish_vector(self.pub, t, angles_from_sections(u, clamp=True), itf.TOPIC_ANGLES_CMD)


def _serve(node: ConversionNode) -> None:
    spin_until(node, node.watchdog.stalled, {itf.TOPIC_SECTIONS_CMD})
    if node.watchdog.stalled():
        node.get_logger().info("the plant has left the graph (no /clock publisher); stopping")


def main(args=None) -> int:
    # stopped by its launcher (SIGINT) is a normal end: EXIT_OK
    return run_node("lpre_conversion", ConversionNode, _serve, args, interrupted=EXIT_OK)


if __name__ == "__main__":
    sys.exit(main())
