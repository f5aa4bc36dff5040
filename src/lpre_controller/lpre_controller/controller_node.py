"""Controller node: the start sequencer, then MPC, PID, LQR or open loop at 10 ms.

Subscribes /lpre/reference (latched) and, once it holds a reference,
/lpre/state_sampled (the plant's state at each control instant, sent before the
period's other ticks); publishes /lpre/sequence_events, /lpre/valve_sections_cmd and
/lpre/controller_status stamped with the state's time (the status's trailing
reference_t is the stamp of the reference the step used, and phase says who
commanded: the start sequencer or the closed loop).

From t = 0 until the run's `handover_s` (parameter, default 1.5 s) the start
sequencer (`lpre_controller.sequencer`) commands the valve sections and the
discrete commands (starter, GG and chamber igniters). At the hand-over the
closed-loop controller (parameter `controller`) is reset on the reference
with the sequencer's last command and handed over (`bench.closed_loop.hand_over`),
then steps on every control tick; the discrete commands keep being sent.

* lockstep (default): it answers every control instant's state, in order.
* realtime: it samples the state stream on simulation time: at each 10 ms
  instant it steps once, with the newest state at or past that instant (the
  queue keeps only the newest). An instant passed without a step (the node
  was busy) or a step slower than the period counts as a deadline miss.

A new reference re-linearises the controller (reset keeps the last command
as u_prev, so the rate limits hold across the switch). On a solver failure
the controller holds its last command and says so in the status.
Tuning: parameters `<controller>.<field>` (e.g. `mpc.q_diag`); their
defaults are the package's config/controller.yaml, and --params-file loads
another file of the same form.

Run: python -m lpre_controller.controller_node --ros-args -p controller:=mpc
"""

from __future__ import annotations

import dataclasses
import enum
import sys
import time
from typing import Any

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from lpre_controller.bench.closed_loop import hand_over, sequence_status
from lpre_controller.errors import ControllerError
from lpre_controller.estimation import parse_estimator
from lpre_controller.registry import ControllerKind, build_controller, load_tuning, settings_class
from lpre_controller.sequencer import StartSequencer
from lpre_controller.step_timing import StepTimer, step_time_line
from lpre_plant.errors import ParameterError
from lpre_plant.graph import contract as itf
from lpre_plant.graph.admission import NonDecreasing, TickSequence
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
from lpre_plant.model.limits import evaluate_limits
from lpre_plant.model.nlss import engine_scaling
from lpre_plant.model.parameters import build_engine
from lpre_plant.model.run_config import RunMode, initial_command_sections

__all__ = ["ControllerNode", "main", "step_time_line"]


def _param_value(v):
    """A settings field as a ROS parameter value (tuples -> lists, enums -> str)."""
    if isinstance(v, enum.Enum):
        return str(v.value)
    if isinstance(v, tuple | list | np.ndarray):
        return [float(e) for e in v]
    return v


class ControllerNode(Node):
    """Thin shell around a controller core of lpre_controller."""

    def __init__(self) -> None:
        super().__init__("lpre_controller")
        self.config = declare_run_config(self)
        self.kind = str(self.declare_parameter("controller", "mpc").value)
        self.mode = declare_run_mode(self)
        timeout = float(self.declare_parameter("clock_timeout_s", 1.0).value)
        if not (np.isfinite(timeout) and timeout > 0.0):
            raise ParameterError(f"clock_timeout_s must be a positive number of seconds, "
                                 f"got {timeout!r}")
        self.watchdog = ClockWatchdog(self, timeout)
        defaults = settings_class(self.kind).from_dict(load_tuning(self.kind))
        values = {}
        for f in dataclasses.fields(defaults):
            default = getattr(defaults, f.name)
            if default is None:  # optional fields keep their library default
                continue
            values[f.name] = self.declare_parameter(
                f"{self.kind}.{f.name}", _param_value(default)).value
        dt = values.get("dt_s")
        if dt is not None and abs(float(dt) - self.config.control_period_s) > 1e-12:
            raise ParameterError(f"{self.kind}.dt_s = {dt} must equal the run's "
                                 f"control_period_s = {self.config.control_period_s}")
        # with noisy sensors the controller may step on a Kalman estimate (estimation.py)
        self.estimator = str(self.declare_parameter("estimator", "none").value)
        parse_estimator(self.estimator)  # one line naming the parameter for another value
        if self.estimator == "none":
            self.controller = build_controller(self.kind, values)
        else:
            self.controller = build_controller(self.kind, values, estimator=self.estimator,
                                               sensors=self.config.sensors)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.sequencer = StartSequencer(self.config)
        self.u_prev = initial_command_sections(self.config)
        self.pub_events = vector_publisher(self, itf.TOPIC_SEQUENCE_EVENTS)
        self.pub_cmd = vector_publisher(self, itf.TOPIC_SECTIONS_CMD)
        self.pub_status = vector_publisher(self, itf.TOPIC_CONTROLLER_STATUS)
        self.references_refused = 0
        self.reference_t = float("nan")  # the stamp of the reference in force (status)
        self.reference: tuple[np.ndarray, np.ndarray] | None = None  # (x_r, u_r) in force
        self._pending_reference: tuple[float, Any] | None = None  # newest, for the next step
        # lockstep with a throttle node: a reference comes stamped at every control instant,
        # and a closed-loop step at t waits for it (so the run does not depend on timing)
        self.reference_each_step = bool(
            self.declare_parameter("reference_each_step", False).value)
        self.newest_reference_t = -float("inf")
        self._deferred: tuple[float, Any] | None = None  # a state waiting for its reference
        self.scaling = engine_scaling(build_engine())
        # references: never going back, at most 1 s after the newest state taken
        # a deep queue: a foreign latched reference must not displace the owner's one
        self.reference_in = VectorInput(self, itf.TOPIC_REFERENCE, self.on_reference,
                                        rule=NonDecreasing(self._now, t_max=self.config.t_end_s),
                                        depth=100)
        self.state_in: VectorInput | None = None
        self.ready: WhenMatched | None = None
        self.extra = declare_extra_subscribers(self)
        self.deadline_misses = 0
        self.steps = 0
        # each closed-loop step call's wall and CPU time: a slow step told from one that
        # was not running (the final lines, `step_timing.step_time_line`)
        self.timed_step = StepTimer(self.controller.step)
        self.next_instant = 0  # realtime: index of the next control instant

    def _now(self) -> float | None:
        return None if self.state_in is None else self.state_in.t

    def allowed_undeclared(self, name: str) -> bool:
        """The other controllers' tuning in the same params file (their own fields only)."""
        kind, _, field = name.partition(".")
        if kind == self.kind or kind not in {k.value for k in ControllerKind}:
            return False
        return field in {f.name for f in dataclasses.fields(settings_class(kind))}

    def _state_rule(self) -> TickSequence:
        # /lpre/state_sampled, lockstep: every control instant once, in order; realtime: any
        # in the span
        cfg = self.config
        return TickSequence(cfg.t_start_s, cfg.control_period_s, cfg.t_end_s,
                            lockstep=self.mode == RunMode.LOCKSTEP)

    def on_set_parameters(self, params) -> SetParametersResult:
        for p in params:
            if p.name.startswith(f"{self.kind}.") or p.name == "controller":
                return SetParametersResult(
                    successful=False,
                    reason=f"{p.name} is read at start-up; restart the node to change it")
        return SetParametersResult(successful=True)

    def on_reference(self, t: float, ref) -> None:
        bad = evaluate_limits(ref[:12], ref[12:], self.scaling).violated()
        if bad:
            self.references_refused += 1
            what = ", ".join(f"{n} by {v:.3g}" for n, v in bad)
            self.get_logger().error(f"refused the reference of t = {t:.3f} s: it violates the "
                                    f"operational limits ({what}); keeping the last one")
        elif self.state_in is not None or self.ready is not None:
            # running: the newest reference is applied at the next control step, so a
            # backlog in the (deep) queue costs one re-linearisation, not one per message
            self._pending_reference = (t, ref)
        if self.state_in is not None or self.ready is not None or bad:
            # the answer for instant t is in (a refused one too: the last one stays)
            self.newest_reference_t = max(self.newest_reference_t, t)
            if self._deferred is not None and self._has_reference_for(self._deferred[0]):
                deferred, self._deferred = self._deferred, None
                self.control(*deferred)
            return
        self._apply_reference(t, ref)
        if self.state_in is None and self.ready is None:
            # listen to the plant only once the conversion hears us: the plant
            # starts when it sees this subscription, so the chain is complete
            self.ready = WhenMatched(
                self, [(self.pub_cmd, 1 + self.extra), (self.pub_status, self.extra),
                       (self.pub_events, 1 + self.extra)],
                self.on_conversion_listening)

    def _has_reference_for(self, t: float) -> bool:
        return self.newest_reference_t >= t - 1e-9

    def _apply_reference(self, t: float, ref) -> None:
        if self.reference is not None and np.array_equal(
                ref, np.concatenate(self.reference)):
            return  # the same reference re-stamped (lockstep throttling): nothing moves
        self.controller.set_reference(ref, self.u_prev)
        self.reference = (np.asarray(ref[:12], dtype=float), np.asarray(ref[12:], dtype=float))
        self.reference_t = t
        self.get_logger().info(f"reference received (t = {t:.3f} s): p_CC_r {ref[2]:.4f}; "
                               "re-linearised")

    def on_conversion_listening(self) -> None:
        if self.mode == RunMode.LOCKSTEP:  # every control instant's state, each answered
            self.state_in = VectorInput(self, itf.TOPIC_STATE_SAMPLED, self.on_state,
                                        rule=self._state_rule())
        else:  # sample() takes the newest state each 10 ms; a backlog would only age it
            self.state_in = VectorInput(self, itf.TOPIC_STATE_SAMPLED, latest_only=True,
                                        rule=self._state_rule())

    def on_state(self, t: float, x) -> None:
        if self.config.is_control_tick(self.config.tick_index(t)):
            if (self.reference_each_step and not self.sequencer.commands(t)
                    and not self._has_reference_for(t)):
                self._deferred = (t, x)  # stepped when the reference stamped t is in
                return
            self.control(t, x)

    def sample(self) -> None:
        """Realtime: step once if the newest state reached the next control instant.

        Instants the newest state has passed without a step are deadline misses
        (the command of the last step stays in force through them)."""
        st = self.state_in
        if st is None or st.t is None:
            return
        cfg = self.config
        k = cfg.tick_index(st.t)
        if k < self.next_instant * cfg.ticks_per_control:
            return
        instant = k // cfg.ticks_per_control
        skipped = instant - self.next_instant if self.steps else 0
        if skipped:
            self.get_logger().warning(f"t = {st.t:.3f} s: {skipped} control instant(s) passed "
                                      "without a step (deadline misses)")
        self.deadline_misses += skipped
        self.next_instant = instant + 1
        self.control(st.t, st.value)

    def control(self, t: float, x) -> None:
        t0 = time.perf_counter()
        if self._pending_reference is not None:
            self._apply_reference(*self._pending_reference)
            self._pending_reference = None
        miss = 0
        in_sequence = self.sequencer.commands(t)
        if in_sequence:
            u, st = self.sequencer.sections(t), sequence_status(t)
        else:
            u, st = self._closed_loop_step(t, x)
        if st is None:
            status_vals = (0.0, float(itf.ControllerStatusCode.FAILED), np.nan, np.nan, 0.0, 0.0)
        else:
            code = int(st.status)
            if code != 0:
                self.get_logger().warning(f"t = {t:.3f} s: {st.status_text}")
            status_vals = (st.solve_time_ms, float(code), st.cost, st.max_violation, st.slack,
                           float(st.iterations))
        elapsed = time.perf_counter() - t0
        if self.mode == RunMode.REALTIME and elapsed > self.config.control_period_s:
            miss = 1
        self.deadline_misses += miss
        self.u_prev = np.asarray(u, dtype=float)
        self.steps += 1
        publish_vector(self.pub_cmd, t, self.u_prev, itf.TOPIC_SECTIONS_CMD)
        # the events after the command: they go straight to the plant, the command through
        # conversion and actuator first (the longer way, so it goes out first)
        publish_vector(self.pub_events, t, self.sequencer.events(t), itf.TOPIC_SEQUENCE_EVENTS)
        phase = itf.ControllerPhase.SEQUENCE if in_sequence else itf.ControllerPhase.CLOSED_LOOP
        vals = np.nan_to_num(np.array([*status_vals, float(self.deadline_misses),
                                       self.reference_t, float(phase)]), nan=-1.0)
        publish_vector(self.pub_status, t, vals, itf.TOPIC_CONTROLLER_STATUS)

    def _closed_loop_step(self, t: float, x):
        """The controller's step at t; at the hand-over it first takes over from the
        sequencer's last command. A controller error holds the last command (None)."""
        if self.sequencer.is_handover(t):
            assert self.reference is not None  # the state is listened to only after one
            hand_over(self.controller, *self.reference, self.u_prev, x)
            self.get_logger().info(f"t = {t:.3f} s: hand-over from the start sequence to "
                                   f"the {self.kind} controller")
        try:
            return self.timed_step(x, t)
        except ControllerError as err:
            self.get_logger().error(f"t = {t:.3f} s: controller failed ({err}); holding")
            return self.u_prev, None


def _serve(node: ControllerNode) -> None:
    # the sampled states are pumped, and the references (a throttle run's backlog is taken
    # at once, the newest applied); realtime samples the newest state after each take
    spin_until(node, node.watchdog.stalled, {itf.TOPIC_STATE_SAMPLED, itf.TOPIC_REFERENCE},
               after=node.sample if node.mode == RunMode.REALTIME else None)
    if node.watchdog.stalled():
        node.get_logger().info("the plant has left the graph (no /clock publisher)")


def _report(node: ControllerNode) -> None:
    print(step_time_line(node.timed_step.wall_ms, node.timed_step.cpu_ms), flush=True)
    print(f"[lpre_controller] stopping after {node.steps} steps: "
          f"{node.deadline_misses} deadline miss(es), "
          f"{node.references_refused} reference(s) refused, "
          f"{node.reference_in.rejected} reference(s) and "
          f"{node.state_in.rejected if node.state_in else 0} state(s) dropped",
          flush=True)


def main(args=None) -> int:
    # stopped by its launcher (SIGINT) is a normal end: EXIT_OK
    return run_node("lpre_controller", ControllerNode, _serve, args, on_stop=_report,
                    interrupted=EXIT_OK)


if __name__ == "__main__":
    sys.exit(main())
