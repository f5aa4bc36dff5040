"""What every node of the graph shares: checked vector inputs, publishing, the
clock watchdog and the run-time parameters (rclpy; the only ROS-facing helper).

Nodes stay thin: they declare parameters, turn them into the library's
settings, and translate topics with `VectorInput` / `publish_vector`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from . import interfaces as itf
from .errors import MessageError
from .scenario import RunConfig

__all__ = ["VectorInput", "publish_vector", "declare_run_config", "ClockWatchdog",
           "vector_publisher"]


class VectorInput:
    """A checked subscription: unpacks, rejects malformed messages with a logged
    error (counted in `rejected`), keeps the last good value, calls on_value."""

    def __init__(self, node: Node, topic: str,
                 on_value: Callable[[float, np.ndarray], None] | None = None) -> None:
        self.node, self.topic = node, topic
        self.names = itf.VECTOR_TOPICS[topic].names
        self.on_value = on_value
        self.t: float | None = None
        self.value: np.ndarray | None = None
        self.received = 0
        self.rejected = 0
        self.sub = node.create_subscription(Float64MultiArray, topic, self._on_msg,
                                            itf.qos_for(topic).to_rclpy())

    def _on_msg(self, msg: Float64MultiArray) -> None:
        try:
            t, v = itf.unpack(msg, self.names, topic=self.topic)
        except MessageError as err:
            self.rejected += 1
            self.node.get_logger().error(f"dropped a message on {self.topic} "
                                         f"({self.rejected} so far): {err}")
            return
        self.t, self.value = t, v
        self.received += 1
        if self.on_value is not None:
            self.on_value(t, v)


def vector_publisher(node: Node, topic: str):
    return node.create_publisher(Float64MultiArray, topic, itf.qos_for(topic).to_rclpy())


def publish_vector(pub, t: float, values: Sequence[float] | np.ndarray, topic: str) -> None:
    pub.publish(itf.pack(t, values, itf.VECTOR_TOPICS[topic].names))


def declare_run_config(node: Node) -> RunConfig:
    """Declare seed, t_start_s, t_end_s, tick_s, control_period_s; return the RunConfig."""
    d = RunConfig()
    seed = node.declare_parameter("seed", d.seed).value
    t0 = node.declare_parameter("t_start_s", d.t_start_s).value
    t1 = node.declare_parameter("t_end_s", d.t_end_s).value
    tick = node.declare_parameter("tick_s", d.tick_s).value
    per = node.declare_parameter("control_period_s", d.control_period_s).value
    return RunConfig(seed=int(seed), t_start_s=float(t0), t_end_s=float(t1), tick_s=float(tick),
                     control_period_s=float(per))


class ClockWatchdog:
    """Follows /clock so a node can stop cleanly once the plant is gone.

    `stalled()` is true when, after the clock first moved, it has not moved for
    timeout_s of wall time and nobody publishes /clock any more, or it has not
    moved for give_up_s whatever the graph says (a lockstep pause for a slow
    solve is not a stall).
    """

    def __init__(self, node: Node, timeout_s: float, give_up_s: float = 60.0) -> None:
        self.node = node
        self.timeout_s, self.give_up_s = timeout_s, give_up_s
        self.last_wall: float | None = None
        self.sim_time: float | None = None
        node.create_subscription(Clock, itf.TOPIC_CLOCK, self._on_clock,
                                 itf.qos_for(itf.TOPIC_CLOCK).to_rclpy())

    def _on_clock(self, msg: Clock) -> None:
        self.sim_time = msg.clock.sec + 1e-9 * msg.clock.nanosec
        self.last_wall = time.monotonic()

    def stalled(self) -> bool:
        if self.last_wall is None:
            return False
        quiet = time.monotonic() - self.last_wall
        if quiet > self.give_up_s:
            return True
        return quiet > self.timeout_s and self.node.count_publishers(itf.TOPIC_CLOCK) == 0


def use_sim_time(node: Node) -> None:
    """Run the node's clock on /clock (the plant's simulation time)."""
    node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
