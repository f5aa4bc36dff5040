"""Live view node: the graph's topics, raw, to a Foxglove WebSocket server while a run goes.

A thin shell around `lpre_plant.recording.live_view.LiveView`: it advertises every topic
at start and subscribes (raw, serialized CDR, as the recorder does) only to the topics
a Foxglove client watches, checked every 0.1 s; a subscription once made stays for the
rest of the run. The subscriptions are best effort (the latched /lpre/reference
reliable and transient-local, so a late viewer still gets it): a reliable publisher
does not wait for a best-effort reader, so a slow viewer never holds up the lockstep
graph, and the node never counts among the subscribers the graph waits for
(`extra_subscribers`). It takes its messages in batches every 10 ms of wall time
(`InputPump`, as the recorder), so it costs the control loop little CPU; in realtime
mode the messages reach the viewer at the pace of the run.

Parameters (``-p name:=value``):

* ``host`` (string, default 127.0.0.1): the address to bind; only a loopback address
  unless ``allow_remote``;
* ``port`` (int, default 8765; 0: any free port, said in the ``ready`` line);
* ``allow_remote`` (bool, default false): allow a host that is not loopback;
* ``topics`` (string array): what to serve, default what the recorder records
  (`contract.recorded_topics`: /clock and every vector topic but /lpre/valve_angles_period);
* ``named`` (bool, default true): also ``TOPIC/named`` JSON channels with named fields;
* ``mode`` (string, lockstep | realtime): the graph's run mode, checked as in every node.

A bad one ends the node at once with one line ``lpre_live_view: bad parameter: ...`` on
stderr and exit status 2 (a port in use included). Stopped by SIGINT or SIGTERM it
stops the server and exits 0.

Run: python -m lpre_plant.recording.live_view_node --ros-args -p port:=8765
Prints JSON lines on stdout: ``ready`` (host, port, url, topics) once the server
listens, ``subscribed`` (topic) when a client first watches a topic, ``closed`` (the
counts) at the end.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Sequence
from functools import partial

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from lpre_plant.errors import ParameterError
from lpre_plant.graph import contract as itf
from lpre_plant.graph.input_pump import InputPump
from lpre_plant.graph.node_support import EXIT_OK, declare_run_mode, run_node
from lpre_plant.recording.layout import CLOCK_TYPE, msgtype_for
from lpre_plant.recording.live_view import DEFAULT_TOPICS, LiveView, LiveViewSettings
from lpre_plant.recording.recorder_node import (
    emit_event,
    overrides_to_parameters,
    refuse_parameter_changes,
)

__all__ = ["LiveViewNode", "main", "run"]

NODE_NAME = "lpre_live_view"
#: Wall time between two takes of the queued messages [s]: a viewer needs no more than
#: 100 takes a second, and each take of several ticks costs less CPU than one per tick.
_BATCH_S = 0.01
#: Wall time between two looks at which topics a client watches [s].
_RECONCILE_S = 0.1
#: Keep-last depth of a subscription: 200 ticks, twice what 0.1 s of a lockstep run
#: faster than real time brings between two takes; older ones a viewer can do without.
_DEPTH = 200


def _qos(topic: str) -> QoSProfile:
    latched = itf.qos_for(topic).transient_local
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1 if latched else _DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if latched else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class LiveViewNode(Node):
    """Subscribes to what a client watches and forwards it to the `LiveView`."""

    def __init__(self, *, parameter_overrides=None) -> None:
        super().__init__(NODE_NAME, parameter_overrides=list(parameter_overrides or []))
        host = self.declare_parameter("host", LiveViewSettings.host).value
        port = self.declare_parameter("port", LiveViewSettings.port).value
        allow = self.declare_parameter("allow_remote", LiveViewSettings.allow_remote).value
        topics = self.declare_parameter("topics", list(DEFAULT_TOPICS)).value
        named = self.declare_parameter("named", LiveViewSettings.named).value
        # a file that exists once the graph runs ("": none): the graph's nodes wait for
        # their listeners by counting subscriptions, so the view subscribes to nothing
        # until then (a viewer's subscription must not stand in for a node's)
        self.start_gate = str(self.declare_parameter("start_gate", "").value)
        declare_run_mode(self)
        if not isinstance(allow, bool):
            raise ParameterError(f"parameter allow_remote must be a bool, got {allow!r}")
        self.settings = LiveViewSettings(host=host, port=port, allow_remote=allow,
                                         topics=tuple(topics), named=bool(named))
        self.view = LiveView(self.settings)
        self.subscribed: dict[str, object] = {}
        refuse_parameter_changes(self, "live view parameters are fixed while it serves")

    def reconcile(self) -> None:
        """Subscribe to each topic a client has started to watch (once the gate is open)."""
        if self.start_gate and not os.path.exists(self.start_gate):
            return
        for topic in sorted(self.view.wanted() - set(self.subscribed)):
            msg_class = Clock if msgtype_for(topic) == CLOCK_TYPE else Float64MultiArray
            self.subscribed[topic] = self.create_subscription(
                msg_class, topic, partial(self.view.forward, topic), _qos(topic), raw=True)
            emit_event("subscribed", topic=topic)


def _serve(node: LiveViewNode) -> int:
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        pump = InputPump(node, executor, batch_s=_BATCH_S)
        emit_event("ready", host=node.settings.host, port=node.view.port, url=node.view.url,
                   topics=list(node.settings.topics))
        node.get_logger().info(f"serving {len(node.settings.topics)} topics on "
                               f"{node.view.url} (Foxglove: Open connection, Foxglove WebSocket)")
        next_look = 0.0
        while rclpy.ok():
            now = time.monotonic()
            if now >= next_look:
                next_look = now + _RECONCILE_S
                node.reconcile()
            pump.spin_once(_RECONCILE_S)
    finally:
        executor.shutdown()
    return EXIT_OK


def _close(node: LiveViewNode) -> int | None:
    node.view.close()
    emit_event("closed", forwarded=node.view.forwarded, named=node.view.named_sent,
               refused=node.view.refused)
    return None


def run(overrides=None, ros_args: Sequence[str] | None = None) -> int:
    """Serve until SIGINT or SIGTERM; the exit status (0 ok, 2 bad parameter)."""
    return run_node(
        NODE_NAME,
        partial(LiveViewNode, parameter_overrides=overrides_to_parameters(overrides)),
        _serve,
        [NODE_NAME, *(ros_args or [])],
        on_stop=_close,
        interrupted=EXIT_OK,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m lpre_plant.recording.live_view_node [--ros-args ...]``."""
    return run(ros_args=list(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
