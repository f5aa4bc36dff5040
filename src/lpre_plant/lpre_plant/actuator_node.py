"""Actuator node: the five valve servos (second-order, rate limited).

The servo loop is internal to the valve: between two control ticks its
motion depends only on the command it holds, not on the engine. So in
lockstep, when the /lpre/valve_angles_cmd stamped at control tick t_k
arrives, it steps the servos through the whole control period and publishes
the actual angles of ticks t_k .. t_k+9 at once on /lpre/valve_angles_period,
the plant's input (one message stamped t_k: every input the plant needs for
those ticks, one round trip per control period instead of one per tick), then
each on /lpre/valve_angles stamped with its tick, what the recording keeps. A
period cut short by the run's end still carries all its ticks (the servo
steps on; the plant integrates those before the end), /lpre/valve_angles only
those. In realtime mode it steps one tick per /lpre/state with the latest
command and publishes /lpre/valve_angles alone. Its servos start
where the open-loop sequence of the run's seed left them at t_start.

Run: python -m lpre_plant.actuator_node [--ros-args -p seed:=3 ...]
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
from lpre_plant.model.run_config import RunMode, servo_at_start

__all__ = ["ActuatorNode", "main"]


class ActuatorNode(Node):
    """Valve actuator servos between the conversion block and the plant."""

    def __init__(self) -> None:
        super().__init__("lpre_actuator", start_parameter_services=False)
        self.config = declare_run_config(self)
        self.mode = declare_run_mode(self)
        self.watchdog = ClockWatchdog(
            self, float(self.declare_parameter("clock_timeout_s", 1.0).value))
        self.servo, self.cmd = servo_at_start(self.config)
        self.pub = vector_publisher(self, itf.TOPIC_ANGLES)
        self.cmd_in: VectorInput | None = None
        extra = declare_extra_subscribers(self)
        if self.mode == RunMode.LOCKSTEP:
            # the plant takes the period's message; the recorder (extra) the ticks'
            self.pub_period = vector_publisher(
                self, itf.TOPIC_ANGLES_PERIOD,
                itf.period_angle_names(self.config.ticks_per_control))
            wants = [(self.pub_period, 1), (self.pub, extra)]
        else:
            wants = [(self.pub, 1 + extra)]
        self.ready = WhenMatched(self, wants, self.on_plant_listening)
        if self.mode == RunMode.REALTIME:  # lockstep needs no state: the commands drive it
            self.state_in = VectorInput(self, itf.TOPIC_STATE, self.on_state, rule=TickSequence(
                self.config.t_start_s, self.config.tick_s, self.config.t_end_s,
                lockstep=False))
        self.ticks = 0

    def on_plant_listening(self) -> None:
        # lockstep: one command per control instant, in order; realtime: any in the span
        cfg = self.config
        self.cmd_in = VectorInput(self, itf.TOPIC_ANGLES_CMD, self.on_command, rule=TickSequence(
            cfg.t_start_s, cfg.control_period_s, cfg.t_end_s,
            lockstep=self.mode == RunMode.LOCKSTEP))

    def on_command(self, t: float, alpha_cmd) -> None:
        self.cmd = alpha_cmd
        if self.mode == RunMode.REALTIME:
            return
        k = self.config.tick_index(t)
        if not self.config.is_control_tick(k):
            self.get_logger().error(f"command stamped {t:.4f} s is not on a control tick; "
                                    "holding it from the next tick on")
            return
        cfg = self.config
        if k >= cfg.n_ticks:  # the final instant's command: no tick follows it
            return
        alphas = [self.servo.step(self.cmd, cfg.tick_s) for _ in range(cfg.ticks_per_control)]
        self.pub_period.publish_values(t, np.concatenate(alphas))
        for i in range(min(cfg.ticks_per_control, cfg.n_ticks - k)):
            publish_vector(self.pub, cfg.tick_time(k + i), alphas[i], itf.TOPIC_ANGLES)
            self.ticks += 1

    def on_state(self, t: float, _x) -> None:
        if self.mode == RunMode.REALTIME and self.config.tick_index(t) < self.config.n_ticks:
            alpha = self.servo.step(self.cmd, self.config.tick_s)
            publish_vector(self.pub, t, alpha, itf.TOPIC_ANGLES)
            self.ticks += 1


def _serve(node: ActuatorNode) -> None:
    spin_until(node, node.watchdog.stalled, {itf.TOPIC_ANGLES_CMD, itf.TOPIC_STATE})
    if node.watchdog.stalled():
        node.get_logger().info("the plant has left the graph (no /clock publisher); "
                               f"stopping after {node.ticks} ticks")


def main(args=None) -> int:
    # stopped by its launcher (SIGINT) is a normal end: EXIT_OK
    return run_node("lpre_actuator", ActuatorNode, _serve, args, interrupted=EXIT_OK)


if __name__ == "__main__":
    sys.exit(main())
