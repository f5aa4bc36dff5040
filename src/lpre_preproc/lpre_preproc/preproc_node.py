"""Preprocessor node: the setpoint service and the latched /lpre/reference.

A thin shell around `lpre_preproc.equilibrium.Preprocessor` (seed paper
Sec. 3.1). Its parameter `setpoint` ([p_CC_r, MR_PI_r, MR_CC_r, MR_GG_r])
is the service: a change is solved in the set-parameters callback, and a
refused setpoint answers successful=false with the reason, publishes nothing
and leaves the reference in force. An accepted one is published on
/lpre/reference (transient local, depth 1) stamped with the simulation time,
and shown in the parameters `reference.*`, which only the node writes. A
setpoint on /lpre/setpoint goes through the same parameter change and is
answered with one reference stamped with the setpoint's own time: the new one,
or, for a setpoint equal to the one in force or a refused one, the reference
in force re-stamped (no solve). So a throttle node that sends a setpoint at
every control instant (lockstep) gets a reference at every instant, and the
controller can wait for it. At
start-up the node publishes the reference of its initial setpoint (nominal by
default) or, if that one is refused, exits with the reason.

Run: python -m lpre_preproc.preproc_node [--ros-args -p setpoint:="[0.7, 5.25, 6.0, 1.0]"]
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from lpre_plant.errors import ParameterError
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
from lpre_preproc.equilibrium import Preprocessor, PreprocSettings, Reference, StartMode
from lpre_preproc.errors import SetpointError
from lpre_preproc.setpoint import NOMINAL_SETPOINT

__all__ = ["PreprocNode", "main"]

_STARTUP_ONLY = ("max_opening_fraction", "enforce_limits", "start", "clock_timeout_s",
                 "stop_with_clock", "mode")
_REFERENCE_PREFIX = "reference."


def _reference_parameters(ref: Reference) -> list[Parameter]:
    """The read-only `reference.*` parameters describing `ref`."""
    name, margin = ref.min_margin
    return [
        Parameter("reference.setpoint", Parameter.Type.DOUBLE_ARRAY,
                  ref.setpoint.as_array().tolist()),
        Parameter("reference.x_r", Parameter.Type.DOUBLE_ARRAY, ref.x_r.tolist()),
        Parameter("reference.u_r", Parameter.Type.DOUBLE_ARRAY, ref.u_r.tolist()),
        Parameter("reference.residual", Parameter.Type.DOUBLE, float(ref.residual_norm)),
        Parameter("reference.solve_time_ms", Parameter.Type.DOUBLE, 1e3 * ref.solve_time_s),
        Parameter("reference.limiting", Parameter.Type.STRING, f"{name} margin {margin:.4g}"),
        Parameter("reference.active_bounds", Parameter.Type.STRING,
                  ",".join(ref.active_bounds)),
    ]


class PreprocNode(Node):
    """The preprocessor service: setpoint parameter in, latched reference out."""

    def __init__(self) -> None:
        super().__init__("lpre_preproc")
        declare_run_mode(self)  # checked as in every node; both modes are served alike
        # stamps references with simulation time, read only when it publishes
        self.sim_clock = LatestClock(self)
        setpoint = self.declare_parameter(
            "setpoint", list(NOMINAL_SETPOINT.as_array().tolist()),
            ParameterDescriptor(description="[p_CC_r, MR_PI_r, MR_CC_r, MR_GG_r]; setting it "
                                "solves the equilibrium and publishes /lpre/reference"),
        ).value
        start = str(self.declare_parameter("start", StartMode.WARM.value).value)
        if start not in {m.value for m in StartMode}:
            raise ParameterError(f"parameter start must be 'warm' or 'cold', got {start!r}")
        settings = PreprocSettings(
            max_opening_fraction=float(self.declare_parameter("max_opening_fraction", 1.0).value),
            enforce_limits=bool(self.declare_parameter("enforce_limits", True).value),
            start=StartMode(start),
        )
        self.watchdog = ClockWatchdog(
            self, float(self.declare_parameter("clock_timeout_s", 1.0).value))
        self.stop_with_clock = bool(self.declare_parameter("stop_with_clock", True).value)
        self.preproc = Preprocessor(settings=settings)
        try:
            self.reference = self.preproc.solve(setpoint)
        except SetpointError as err:  # refuse to start
            raise SetpointError(f"parameter setpoint refused: {err}") from err
        self._pending: Reference | None = None
        self._writing_reference = False
        self._stamp: float | None = None  # the stamp of the setpoint being answered
        self._last_published: tuple[float, Any] | None = None
        self.published = 0
        self.refused = 0
        for param in _reference_parameters(self.reference):
            self.declare_parameter(param.name, param.value, ParameterDescriptor(
                description="reference in force (read-only: written by the node)"))
        self.pub = vector_publisher(self, itf.TOPIC_REFERENCE)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.add_post_set_parameters_callback(self.on_parameters_set)
        # setpoints never going back, at most 1 s after the newest /clock
        self.setpoint_in = VectorInput(self, itf.TOPIC_SETPOINT, self.on_setpoint,
                                       rule=NonDecreasing(self.sim_clock.now_s))
        self._publish()

    def on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate a parameter change; a new setpoint is solved here and refused if infeasible."""
        self._pending = None
        for p in params:
            if p.name.startswith(_REFERENCE_PREFIX) and not self._writing_reference:
                return SetParametersResult(
                    successful=False,
                    reason=f"{p.name} is read-only: it shows the reference in force; set "
                           "'setpoint' instead")
            if p.name in _STARTUP_ONLY:
                return SetParametersResult(
                    successful=False,
                    reason=f"{p.name} is read at start-up; restart the node to change it")
            if p.name == "setpoint":
                try:
                    self._pending = self.preproc.equilibrium(p.value)
                except SetpointError as err:
                    self.refused += 1
                    self.get_logger().error(f"setpoint {list(p.value)} refused: {err}")
                    return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def on_parameters_set(self, params: list[Parameter]) -> None:
        """After an accepted setpoint: put its reference in force and publish it."""
        if self._pending is None or not any(p.name == "setpoint" for p in params):
            return
        self.reference = self.preproc.solve(self._pending.setpoint)  # solved: a cache hit
        self._pending = None
        self._writing_reference = True
        try:
            self.set_parameters(_reference_parameters(self.reference))
        finally:
            self._writing_reference = False
        self._publish()

    def on_setpoint(self, t: float, values) -> None:
        """A setpoint on /lpre/setpoint: the same path as a parameter change, answered
        with a reference stamped t (the one in force re-stamped when it is the same
        setpoint or refused)."""
        self._stamp = t
        try:
            if list(values) == self.reference.setpoint.as_array().tolist():
                self._publish(log=False)
                return
            result = self.set_parameters([Parameter(
                "setpoint", Parameter.Type.DOUBLE_ARRAY, [float(v) for v in values])])[0]
            if not result.successful:
                self.get_logger().error(f"/lpre/setpoint at t = {t:.3f} s refused: "
                                        f"{result.reason}; the reference in force stays")
                self._publish(log=False)
        finally:
            self._stamp = None

    def _publish(self, log: bool = True) -> None:
        # a setpoint's own stamp; else the newest /clock (0 before the plant's first)
        t = self._stamp if self._stamp is not None else (self.sim_clock.now_s() or 0.0)
        vector = self.reference.as_vector()
        if self._last_published is not None and self._last_published[0] == t and np.array_equal(
                self._last_published[1], vector):
            return  # this very message is out already (the first setpoint at the start)
        publish_vector(self.pub, t, vector, itf.TOPIC_REFERENCE)
        self._last_published = (t, vector)
        self.published += 1
        if not log:
            return
        ref = self.reference
        name, margin = ref.min_margin
        self.get_logger().info(
            f"reference published (t = {t:.3f} s) for {ref.setpoint.describe()}: residual "
            f"{ref.residual_norm:.1e}, solved in {1e3 * ref.solve_time_s:.1f} ms, limiting "
            f"{name} (margin {margin:.3g})")


    def destroy_node(self) -> None:
        self.sim_clock.destroy()
        super().destroy_node()


def _serve(node: PreprocNode) -> None:
    spin_until(node, lambda: node.stop_with_clock and node.watchdog.stalled())
    if node.watchdog.stalled():
        node.get_logger().info("the plant has left the graph (no /clock publisher); stopping")


def main(args=None) -> int:
    # stopped by its launcher (SIGINT) is a normal end: EXIT_OK
    return run_node("lpre_preproc", PreprocNode, _serve, args, interrupted=EXIT_OK)


if __name__ == "__main__":
    sys.exit(main())
