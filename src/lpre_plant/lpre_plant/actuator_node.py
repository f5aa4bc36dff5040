"""Actuator node: the five valve servos (second-order, rate limited).

Ticks with the plant: on each /lpre/state stamped t_k it advances the servos
by one tick holding the angle command and publishes the actual angles on
/lpre/valve_angles stamped t_k. At control ticks (lockstep) it first waits for
the /lpre/valve_angles_cmd stamped t_k; in between, and in realtime mode, it
holds the latest command. Its servos start where the open-loop sequence of
the run's seed left them at t_start.

Run: python -m lpre_plant.actuator_node [--ros-args -p seed:=3 ...]
"""

from __future__ import annotations

import sys

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from . import interfaces as itf
from .node_support import (
    ClockWatchdog,
    VectorInput,
    declare_run_config,
    publish_vector,
    vector_publisher,
)
from .scenario import servo_at_start

__all__ = ["ActuatorNode", "main"]


class ActuatorNode(Node):
    """Valve actuator servos between the conversion block and the plant."""

    def __init__(self) -> None:
        super().__init__("lpre_actuator")
        self.config = declare_run_config(self)
        self.mode = self.declare_parameter("mode", "lockstep").value
        self.watchdog = ClockWatchdog(
            self, float(self.declare_parameter("clock_timeout_s", 1.0).value))
        self.servo, self.cmd = servo_at_start(self.config)
        self.cmds: dict[int, object] = {}
        self.pending: list[tuple[int, float]] = []
        self.pub = vector_publisher(self, itf.TOPIC_ANGLES)
        self.cmd_in = VectorInput(self, itf.TOPIC_ANGLES_CMD, self.on_command)
        self.state_in = VectorInput(self, itf.TOPIC_STATE, self.on_state)
        self.ticks = 0

    def on_command(self, t: float, alpha_cmd) -> None:
        k = self.config.tick_index(t)
        if self.mode == "realtime":
            self.cmd = alpha_cmd
            return
        self.cmds[k] = alpha_cmd
        self._advance()

    def on_state(self, t: float, _x) -> None:
        self.pending.append((self.config.tick_index(t), t))
        self._advance()

    def _advance(self) -> None:
        """Step the servos for every pending tick whose command is known."""
        while self.pending:
            k, t = self.pending[0]
            if self.mode == "lockstep" and self.config.is_control_tick(k):
                if k not in self.cmds:
                    return  # wait for the controller's command of this tick
                self.cmd = self.cmds.pop(k)
            self.pending.pop(0)
            alpha = self.servo.step(self.cmd, self.config.tick_s)
            publish_vector(self.pub, t, alpha, itf.TOPIC_ANGLES)
            self.ticks += 1


def main(args=None) -> None:
    rclpy.init(args=args)
    node = None
    try:
        node = ActuatorNode()
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        while rclpy.ok() and not node.watchdog.stalled():
            ex.spin_once(timeout_sec=0.1)
        if node.watchdog.stalled():
            node.get_logger().info(
                f"/clock stopped at t = {node.watchdog.sim_time:.3f} s (plant gone); "
                f"stopping after {node.ticks} ticks")
    except KeyboardInterrupt:
        pass
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    sys.exit(0)


if __name__ == "__main__":
    main()
