"""Plant node: the engine simulator and the owner of simulation time.

It starts at t_start (the start command, t = 0, by default; a later t_start
begins where the start sequence has brought the engine by then, replayed in
process), waits until the graph is ready, then ticks: each tick it publishes
/lpre/state stamped t_k (and at each control instant /lpre/outputs and
/lpre/state_sampled, the controller's input, and /clock: every tick in
realtime) and advances to t_k+1 with the valve angles stamped t_k; at each
control instant it first takes the start sequence's discrete commands stamped
t_k (/lpre/sequence_events: the starter and the igniters light when their
command comes, plus the engine's own delays). /lpre/state carries what the run's sensors measure
(`model.sensors`, parameter `sensors`); with sensors that are not ideal the
true state goes on /lpre/state_true too, which the report scores. The run's
faults (parameter `faults`) act in the compiled plant.

* lockstep (default): it waits for those angles and commands; a tick that does
  not get them within input_timeout_s is an error naming the node and the tick.
  The angles come a control period at a time, on /lpre/valve_angles_period (the
  actuator's copy of the period's /lpre/valve_angles in one message).
  A control instant's /lpre/state_sampled and /lpre/outputs go out first, the
  /lpre/state of the ticks since the last instant and the instant's /clock after
  them (`publish_tick`).
* realtime: paced by the wall clock at realtime_factor; it uses the latest
  angles and commands it has.

Run: python -m lpre_plant.plant_node [--ros-args -p seed:=3 ...]
"""

from __future__ import annotations

import os
import sys
import time
from typing import Any

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from lpre_plant.graph import contract as itf
from lpre_plant.graph.admission import TickSequence
from lpre_plant.graph.input_pump import InputPump
from lpre_plant.graph.node_support import (
    EXIT_INTERRUPTED,
    VectorInput,
    declare_extra_subscribers,
    declare_run_config,
    declare_run_mode,
    publish_vector,
    run_node,
    vector_publisher,
)
from lpre_plant.graph.wire import encode_clock
from lpre_plant.model.run_config import RunMode, run_start

__all__ = ["PlantNode", "main"]


def _clock_bytes(t: float) -> bytes:
    """The serialized /clock of simulation time t [s], to the nearest ns."""
    return encode_clock(int(round(t * 1e9)))


class PlantNode(Node):
    """The engine plant and the simulation clock."""

    def __init__(self) -> None:
        super().__init__("lpre_plant", start_parameter_services=False)
        self.config = declare_run_config(self)
        self.mode = declare_run_mode(self)
        self.input_timeout_s = float(self.declare_parameter("input_timeout_s", 30.0).value)
        self.ready_timeout_s = float(self.declare_parameter("ready_timeout_s", 30.0).value)
        # /lpre/state_sampled: the controller(s); the recorder and live view (extra) come on top
        self.controllers = int(self.declare_parameter("ready_controllers", 1).value)
        self.realtime_factor = float(self.declare_parameter("realtime_factor", 1.0).value)
        # a launcher that starts the plant with the others (its imports and start-up off the
        # critical path) names a file it creates once the run may begin ("": no gate)
        self.start_gate = str(self.declare_parameter("start_gate", "").value)
        # after the graph is matched, this long for the readers to match back
        self.settle_s = float(self.declare_parameter("settle_s", 1.0).value)
        self.extra = declare_extra_subscribers(self)
        # /lpre/outputs: the recorder (extra) and, in lockstep throttling, the throttle node,
        # which must hear every control instant from the first
        self.outputs_subscribers = int(
            self.declare_parameter("ready_outputs_subscribers", self.extra).value)
        # /lpre/state: the recorder (extra) unless told otherwise; realtime: the actuator
        # too, which steps its servo on each state
        self.state_subscribers = int(
            self.declare_parameter("ready_state_subscribers", self.extra).value)
        self.state_subscribers += 1 if self.mode == RunMode.REALTIME else 0
        self.plant, servo, self.sensors = run_start(self.config)
        # /lpre/state is what the sensors measure; the true state goes on /lpre/state_true
        # when they are not ideal (with ideal sensors the two are the same values)
        self.publish_true = not self.config.sensors.is_ideal
        self.pub_clock = self.create_publisher(Clock, itf.TOPIC_CLOCK,
                                               itf.qos_for(itf.TOPIC_CLOCK).to_rclpy())
        self.pub_state = vector_publisher(self, itf.TOPIC_STATE)
        self.pub_true = (vector_publisher(self, itf.TOPIC_STATE_TRUE) if self.publish_true
                         else None)
        self.pub_outputs = vector_publisher(self, itf.TOPIC_OUTPUTS)
        self.pub_sampled = vector_publisher(self, itf.TOPIC_STATE_SAMPLED)
        # lockstep: the ticks measured since the last control instant, published after it
        self.unpublished: list[tuple[float, Any, Any]] = []
        self.angles: dict[int, object] = {}
        self.events: dict[int, object] = {}
        self.latest_angles = servo.alpha.copy()  # realtime: held until the actuator speaks
        # lockstep: the angles of control period 0, 1, 2, ... each once, a message a
        # period; realtime: a tick's at a time, any in the span
        cfg = self.config
        if self.mode == RunMode.LOCKSTEP:
            self.angles_topic = itf.TOPIC_ANGLES_PERIOD
            self.angles_in = VectorInput(
                self, itf.TOPIC_ANGLES_PERIOD, self.on_period_angles,
                rule=TickSequence(cfg.t_start_s, cfg.control_period_s, cfg.t_end_s),
                names=itf.period_angle_names(cfg.ticks_per_control))
        else:
            self.angles_topic = itf.TOPIC_ANGLES
            self.angles_in = VectorInput(self, itf.TOPIC_ANGLES, self.on_angles, rule=TickSequence(
                cfg.t_start_s, cfg.tick_s, cfg.t_end_s, lockstep=False))
        # the sequence's discrete commands: one per control instant (lockstep), any (realtime)
        self.events_in = VectorInput(self, itf.TOPIC_SEQUENCE_EVENTS, self.on_events,
                                     rule=TickSequence(self.config.t_start_s,
                                                       self.config.control_period_s,
                                                       self.config.t_end_s,
                                                       lockstep=self.mode == RunMode.LOCKSTEP))
        self.executor_ = SingleThreadedExecutor()
        self.executor_.add_node(self)
        self.pump = InputPump(self, self.executor_, {self.angles_topic, itf.TOPIC_SEQUENCE_EVENTS})

    def on_angles(self, t: float, alpha) -> None:
        self.angles[self.config.tick_index(t)] = alpha
        self.latest_angles = alpha

    def on_period_angles(self, t: float, flat) -> None:
        """Lockstep: the angles of the control period that starts at t, tick by tick."""
        k, n = self.config.tick_index(t), len(itf.ANGLE_NAMES)
        for i, alpha in enumerate(flat.reshape(-1, n)):
            self.angles[k + i] = alpha

    def on_events(self, t: float, levels) -> None:
        if self.mode == RunMode.REALTIME:
            self.plant.apply_events(t, levels)  # at once: the plant runs on, paced
        else:
            self.events[self.config.tick_index(t)] = levels

    def _wait_for(self, inbox: dict, k: int, timeout_s: float) -> bool:
        """Lockstep: until the input for tick k is in `inbox` (served by the pump, which
        returns once it is)."""
        deadline = time.monotonic() + timeout_s
        while k not in inbox:
            if time.monotonic() > deadline:
                return False
            self.pump.spin_once(0.005, until=lambda: k in inbox)
        return True

    def _spin_until(self, done, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > deadline:
                return False
            self.executor_.spin_once(timeout_sec=0.01)
        return True

    def wait_until_ready(self) -> bool:
        """Wait for the start gate (when one is named: no time limit, the launcher
        supervises), then until the controller (and the recorder, when counted) listen to
        /lpre/state and the actuator publishes the angles (/lpre/valve_angles_period in
        lockstep)."""
        if self.start_gate:
            self._spin_until(lambda: os.path.exists(self.start_gate), float("inf"))
            self.get_logger().info("start gate open")
        ok = self._spin_until(
            lambda: self.pub_sampled.get_subscription_count() >= self.controllers + self.extra
            and self.pub_state.get_subscription_count() >= self.state_subscribers
            and self.pub_clock.get_subscription_count() >= self.extra
            and self.pub_outputs.get_subscription_count() >= self.outputs_subscribers
            and (self.pub_true is None or self.pub_true.get_subscription_count() >= self.extra)
            and self.count_publishers(self.angles_topic) >= 1
            and self.count_publishers(itf.TOPIC_SEQUENCE_EVENTS) >= 1, self.ready_timeout_s)
        if ok:
            self.get_logger().info("graph matched")
        if ok and self.settle_s > 0.0:
            self._spin_until(lambda: False, self.settle_s)  # let discovery settle both ways
        return ok

    def publish_tick(self, k: int) -> None:
        """Tick k's state measured (in tick order, as the sensors need) and published.

        A control instant's state goes out at once on /lpre/state_sampled, with
        /lpre/outputs, for the controller and the throttle node. In lockstep the
        ticks since the last control instant go out after it, in tick order, on
        /lpre/state (and /lpre/state_true), and /clock once, at the newest of them:
        the controller, conversion and actuator work on the instant while the plant
        publishes the rest, instead of after it, and no node of a lockstep graph
        reads the time between two instants (each vector carries its tick's stamp),
        so a /clock per tick cost two processes a message each for nothing.
        Realtime publishes /clock and the state at every tick."""
        cfg = self.config
        t = cfg.tick_time(k)
        x_true = self.plant.measured_state()
        y = self.sensors.measure(cfg.first_tick + k, t, x_true)
        self.unpublished.append((t, y, x_true))
        control = cfg.is_control_tick(k)
        if control:
            publish_vector(self.pub_sampled, t, y, itf.TOPIC_STATE_SAMPLED)
            publish_vector(self.pub_outputs, t, self.plant.outputs(), itf.TOPIC_OUTPUTS)
        if control or k == cfg.n_ticks or self.mode != RunMode.LOCKSTEP:
            for t_j, y_j, x_j in self.unpublished:
                publish_vector(self.pub_state, t_j, y_j, itf.TOPIC_STATE)
                if self.pub_true is not None:
                    publish_vector(self.pub_true, t_j, x_j, itf.TOPIC_STATE_TRUE)
            self.pub_clock.publish(_clock_bytes(t))
            self.unpublished.clear()

    def run(self) -> int:
        """The continuous phase; returns the process exit code."""
        log = self.get_logger()
        cfg = self.config
        if not self.wait_until_ready():
            log.error(f"graph not ready after {self.ready_timeout_s} s: "
                      f"{self.pub_sampled.get_subscription_count()} subscriber(s) on "
                      f"{itf.TOPIC_STATE_SAMPLED} (need {self.controllers + self.extra}), "
                      f"{self.pub_state.get_subscription_count()} on "
                      f"{itf.TOPIC_STATE} (need {self.state_subscribers}), "
                      f"{self.count_publishers(self.angles_topic)} publisher(s) on "
                      f"{self.angles_topic}")
            return 3
        log.info(f"ready: {self.mode} run, seed {cfg.seed}, {cfg.t_start_s} s to {cfg.t_end_s} s")
        wall0 = time.monotonic()
        self.t_step = self.t_wait = self.t_publish = 0.0
        for k in range(cfg.n_ticks + 1):
            t = cfg.tick_time(k)
            c0 = time.perf_counter()
            self.publish_tick(k)
            c1 = time.perf_counter()
            self.t_publish += c1 - c0
            if k == cfg.n_ticks:
                break
            if self.mode == RunMode.LOCKSTEP:
                if cfg.is_control_tick(k):
                    if not self._wait_for(self.events, k, self.input_timeout_s):
                        log.error(f"no {itf.TOPIC_SEQUENCE_EVENTS} from the controller for "
                                  f"tick {k} (t = {t:.3f} s) within {self.input_timeout_s} s; "
                                  "stopping")
                        return 4
                    self.plant.apply_events(t, self.events.pop(k))
                if not self._wait_for(self.angles, k, self.input_timeout_s):
                    log.error(f"no {self.angles_topic} from the actuator for tick {k} "
                              f"(t = {t:.3f} s) within {self.input_timeout_s} s; stopping")
                    return 4
                alpha = self.angles.pop(k)
            else:
                target = wall0 + (t + cfg.tick_s - cfg.t_start_s) / self.realtime_factor
                while (rest := target - time.monotonic()) > 0.0:
                    self.pump.spin_once(min(rest, 0.01))
                alpha = self.latest_angles
            c2 = time.perf_counter()
            self.t_wait += c2 - c1
            self.plant.t = t
            self.plant.step(alpha, cfg.tick_s)
            self.t_step += time.perf_counter() - c2
        wall = time.monotonic() - wall0
        log.info(f"done: {cfg.t_end_s - cfg.t_start_s:.3f} s simulated in {wall:.3f} s wall "
                 f"(real-time factor {(cfg.t_end_s - cfg.t_start_s) / wall:.2f}); "
                 f"{self.angles_in.rejected} angle message(s) and "
                 f"{self.events_in.rejected} sequence command message(s) dropped")
        log.info(f"time split: plant integration {self.t_step:.3f} s, publishing "
                 f"{self.t_publish:.3f} s, waiting for the rest of the graph {self.t_wait:.3f} s")
        self._spin_until(lambda: False, 0.2)  # let the last messages go out
        return 0


def main(args=None) -> int:
    # a run stopped by SIGINT before t_end did not complete: EXIT_INTERRUPTED
    return run_node("lpre_plant", PlantNode, PlantNode.run, args, interrupted=EXIT_INTERRUPTED)


if __name__ == "__main__":
    sys.exit(main())
