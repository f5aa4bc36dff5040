"""Throttle node: a p_CC_r profile played on /lpre/setpoint on simulation time.

After the start-up the engine follows a throttle profile (docs/results.md,
"Throttling"). In process, `bench.schedule.ReferenceSchedule` moves the
controller's reference itself; in the graph this node is the "operator" of
DESIGN.md: it moves the setpoint towards the profile's demand at most
`rate_max_per_s` (`SetpointLimiter`, the same code as in process); the value
changes each time the setpoint has moved by `publish_dp` or come to rest. The
preprocessor solves each new one and publishes its reference; the controller
re-linearises on it.

* lockstep (default): the node reacts to simulation time, not to a wall-clock
  timer. It follows the plant's /lpre/outputs, which the plant publishes at
  every control instant t_k (whole `control_period_s`) before it waits for the
  controller, and for each one publishes the setpoint in force, stamped t_k,
  on /lpre/setpoint; the preprocessor answers each with the reference stamped
  t_k (re-stamped when the setpoint did not change), and the controller, told
  to (`reference_each_step`), steps at t_k only with that reference in. The
  plant cannot pass t_k before the controller's command, so every setpoint
  enters the lockstep at its instant and two runs publish the same messages.
* realtime: a wall-clock timer (`period_s`) samples the newest /clock and
  publishes only when the setpoint has moved.

Parameters: `profile` (flat [t0, p0, t1, p1, ...], default
`bench.schedule.default_profile()`), `rate_max_per_s` (0.5),
`publish_dp` (0.01), `mixture_ratios` ([MR_PI_r, MR_CC_r, MR_GG_r],
[5.25, 6.0, 1.0]), `period_s` (wall-clock period of the check, 0.005 s),
`subscribers` (how many listeners make it log "ready", 1), `clock_timeout_s`,
`control_period_s` (lockstep: the instants, 0.01 s), `mode` (the graph's
lockstep | realtime). A bad parameter ends the node with one line on stderr
and exit 2.

Run: python -m lpre_controller.throttle_node [--ros-args -p profile:="[3.0, 1.0, 4.0, 0.7]"]
"""

from __future__ import annotations

import math
import sys

import rclpy
import rclpy.clock
from rclpy.node import Node

from lpre_controller.bench.schedule import (
    ScheduleError,
    SetpointLimiter,
    ThrottleProfile,
    default_profile,
)
from lpre_plant.graph import contract as itf
from lpre_plant.graph.admission import NonDecreasing
from lpre_plant.graph.input_pump import LatestClock
from lpre_plant.graph.node_support import (
    EXIT_OK,
    ClockWatchdog,
    VectorInput,
    declare_run_mode,
    publish_vector,
    run_node,
    spin_until,
    vector_publisher,
)
from lpre_plant.model.run_config import CONTROL_PERIOD_S, RunMode

__all__ = ["ThrottleNode", "profile_from_flat", "main"]


def profile_from_flat(values) -> ThrottleProfile:
    """A profile from [t0, p0, t1, p1, ...] (ScheduleError if malformed)."""
    vals = [float(v) for v in values]
    if len(vals) < 2 or len(vals) % 2:
        raise ScheduleError(f"profile must be pairs t, p_cc: an even number >= 2 of values, "
                            f"got {len(vals)}")
    return ThrottleProfile(tuple(zip(vals[0::2], vals[1::2], strict=True)))


class ThrottleNode(Node):
    """Publishes the rate-limited setpoint of a throttle profile on /lpre/setpoint."""

    def __init__(self) -> None:
        super().__init__("lpre_throttle", start_parameter_services=False)
        self.mode = declare_run_mode(self)
        flat = [v for pt in default_profile().points for v in pt]
        prof = self.declare_parameter("profile", flat).value
        rate = float(self.declare_parameter("rate_max_per_s", 0.5).value)
        dp = float(self.declare_parameter("publish_dp", 0.01).value)
        mrs = [float(v) for v in self.declare_parameter("mixture_ratios", [5.25, 6.0, 1.0]).value]
        period = float(self.declare_parameter("period_s", 0.005).value)
        if len(mrs) != 3 or not all(math.isfinite(v) and v > 0.0 for v in mrs):
            raise ScheduleError(f"mixture_ratios must be 3 positive numbers, got {mrs}")
        if not (math.isfinite(period) and period > 0.0):
            raise ScheduleError(f"period_s must be positive, got {period}")
        self.profile = profile_from_flat(prof)
        self.limiter = SetpointLimiter(self.profile, rate, dp)
        self.mixture_ratios = mrs
        self.t_first = self.profile.points[0][0]
        self.watchdog = ClockWatchdog(
            self, float(self.declare_parameter("clock_timeout_s", 1.0).value))
        self.clock = LatestClock(self)
        self.pub = vector_publisher(self, itf.TOPIC_SETPOINT)
        self.period = float(self.declare_parameter("control_period_s",
                                                   CONTROL_PERIOD_S).value)
        if not (math.isfinite(self.period) and self.period > 0.0):
            raise ScheduleError(f"control_period_s must be positive, got {self.period}")
        self.value: float | None = None  # the setpoint in force (lockstep)
        self.next_instant: int | None = None  # lockstep: index of the next control instant
        # the preprocessor (and a recorder) must hear the first setpoint: the
        # launcher starts the plant once this node has logged "ready"
        self.subscribers = int(self.declare_parameter("subscribers", 1).value)
        self.ready = False
        self.published = 0
        if self.mode == RunMode.LOCKSTEP:
            # the plant's outputs of every control instant (reliable, signed, in order):
            # no instant can be missed, and 10 times fewer messages than /clock
            self.outputs_in = VectorInput(self, itf.TOPIC_OUTPUTS, self.on_instant,
                                          rule=NonDecreasing(lambda: None))
            self.create_timer(period, self.check_ready, clock=rclpy.clock.Clock())
        else:
            self.create_timer(period, self.on_check, clock=rclpy.clock.Clock())
        self.get_logger().info(f"profile {list(self.profile.points)}, rate {rate} /s, "
                               f"publish every {dp} of p_CC_r")

    def check_ready(self) -> None:
        if not self.ready and self.pub.get_subscription_count() >= self.subscribers:
            self.ready = True
            self.get_logger().info(f"ready: {self.subscribers} subscriber(s) on "
                                   f"{itf.TOPIC_SETPOINT}")

    def on_instant(self, t: float, _outputs) -> None:
        """Lockstep: the setpoint of every control instant up to t, in order."""
        if self.next_instant is None:
            self.next_instant = math.ceil(t / self.period - 1e-6)
        while self.next_instant * self.period <= t + 1e-9:
            t_k = self.next_instant * self.period
            p = self.limiter.update(t_k)
            if self.limiter.due() or self.value is None:
                self.value = p
            publish_vector(self.pub, t_k, [self.value, *self.mixture_ratios],
                           itf.TOPIC_SETPOINT)
            self.published += 1
            self.next_instant += 1

    def on_check(self) -> None:
        self.check_ready()
        t = self.clock.now_s()
        if t is None or t < self.t_first:
            return
        p = self.limiter.update(t)
        if self.limiter.due():
            publish_vector(self.pub, t, [p, *self.mixture_ratios], itf.TOPIC_SETPOINT)
            self.published += 1

    def destroy_node(self) -> None:
        self.clock.destroy()
        super().destroy_node()


def _serve(node: ThrottleNode) -> None:
    spin_until(node, node.watchdog.stalled)
    node.get_logger().info(f"{node.published} setpoints published; the plant has left the "
                           "graph, stopping")


def main(args=None) -> int:
    # stopped by its launcher (SIGINT) is a normal end: EXIT_OK
    return run_node("lpre_throttle", ThrottleNode, _serve, args, interrupted=EXIT_OK)


if __name__ == "__main__":
    sys.exit(main())
