"""Recorder node: every topic of the graph to one rosbag2-style MCAP file.

It subscribes raw (serialized CDR, no deserialization) to /clock and the
/lpre/* topics with the publishers' reliability and durability (the latched
/lpre/reference transient-local) and a deep keep-last history, so lockstep
bursts lose nothing. Each message is logged at the simulation time it holds
(``data[0]`` of a vector, the value of a /clock message). A message whatever it
holds is recorded: one without a usable stamp (undecodable, empty, NaN or
infinite, outside 0 <= t <= 1e6 s) is logged at its receive time (the newest
/clock, else the last log time) and counted per topic and cause; the counts are
in the final log line, the ``closed`` event and the file's ``lpre_recorder``
metadata record (`FALLBACKS_KEY`). In a keyed graph (the launcher's LPRE_RUN_KEY) the
recorder writes the run's key at start in an ``lpre_run`` metadata record (`RUN_METADATA`,
`RUN_KEY_FIELD`): the recording is the trusted record of the run, and its readers check
each message's code with it as the nodes do. A topic's channel is created
at its first message, with the QoS its publishers offer and their type hash
(as rosbag2 does). The current chunk goes to disk every ``flush_period_s`` of
wall time, so a recorder killed with SIGKILL leaves a file readable up to the
last flush (`lpre_plant.recording.recovery.recover` completes it). SIGINT and SIGTERM
finalise the file: the queued messages are taken, then the rosbag2 metadata
record and the summary are written.

Parameters (``--ros-args --params-file FILE`` or ``-p name:=value``):

* ``output`` (string, required): the ``.mcap`` file to write;
* ``topics`` (string array): what to record, default /clock and every vector topic but
  /lpre/valve_angles_period (a copy of /lpre/valve_angles, `contract.recorded_topics`);
* ``chunk_size`` (int, bytes, default 65536): chunk size of the MCAP writer;
* ``flush_period_s`` (double, default 0.5): wall time between forced flushes, 0 = none;
* ``history_depth`` (int, default 1000): keep-last depth of the subscriptions;
* ``overwrite`` (bool, default false): replace an existing output file;
* ``mode`` (string, lockstep | realtime): the graph's run mode, checked as in every node.

They are fixed once the node runs; a later change is refused. A bad one ends
the node at once with one line on stderr and exit status 2.

Run: python -m lpre_plant.recording.recorder_node --ros-args -p output:=run.mcap
(scripts/record.py wraps this with plain options). Prints JSON lines on
stdout: ``ready`` once subscribed, ``first`` with the topic when a topic's
first message is in (a launcher waits for the latched reference with it),
``closed`` with the counts when done.
"""

from __future__ import annotations

import atexit
import json
import signal
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from lpre_plant import __version__
from lpre_plant.errors import ParameterError, RecordingError
from lpre_plant.graph import contract as itf
from lpre_plant.graph.input_pump import InputPump, spin_until_quiet
from lpre_plant.graph.node_support import (
    EXIT_FAILED,
    EXIT_OK,
    declare_run_mode,
    node_key,
    run_node,
)
from lpre_plant.recording.cdr import message_stamp
from lpre_plant.recording.layout import (
    CLOCK_TYPE,
    DEFAULT_CHUNK_SIZE,
    INFINITE_NS,
    VECTOR_TYPE,
    msgtype_for,
)
from lpre_plant.recording.qos import OfferedQos
from lpre_plant.recording.reader import RUN_KEY_FIELD, RUN_METADATA
from lpre_plant.recording.writer import BagSummary, BagWriter

__all__ = [
    "DEFAULT_TOPICS",
    "FALLBACKS_KEY",
    "RECORDER_METADATA",
    "RUN_KEY_FIELD",
    "RUN_METADATA",
    "Recorder",
    "RecorderSettings",
    "StopSignals",
    "describe_fallbacks",
    "emit_event",
    "main",
    "offered_qos",
    "overrides_to_parameters",
    "refuse_parameter_changes",
    "run",
]

#: /clock and every vector topic of the contract that a recording holds (all but the
#: per-period copy of the valve angles: contract.VectorTopic.recorded).
DEFAULT_TOPICS: tuple[str, ...] = itf.recorded_topics()
_MESSAGE_CLASSES = {CLOCK_TYPE: Clock, VECTOR_TYPE: Float64MultiArray}
#: The MCAP metadata record the recorder writes at close, and its key holding the log-time
#: fallbacks as JSON ``{topic: {cause: count}}`` (causes: `lpre_plant.recording.cdr.STAMP_CAUSES`).
RECORDER_METADATA = "lpre_recorder"
FALLBACKS_KEY = "log_time_fallbacks"
# After a stop is asked for: keep taking messages until none came for this long.
_DRAIN_QUIET_S = 0.3
_DRAIN_MAX_S = 2.0
#: Wall time between two takes of the queued messages: the recorder is off the
#: control loop, so it takes several ticks per wake (a third of the CPU of one
#: wake per message); 5 ms of ticks is far below any history depth.
_BATCH_S = 0.005


@dataclass(frozen=True)
class RecorderSettings:
    """The recorder's parameters, checked."""

    output: Path
    topics: tuple[str, ...] = DEFAULT_TOPICS
    chunk_size_bytes: int = DEFAULT_CHUNK_SIZE
    flush_period_s: float = 0.5
    history_depth: int = 1000
    overwrite: bool = False

    def __post_init__(self) -> None:
        if not str(self.output) or self.output.suffix != ".mcap":
            raise RecordingError(
                f"parameter output must name a .mcap file, got {str(self.output)!r}"
            )
        if not self.topics:
            raise RecordingError("parameter topics must name at least one topic")
        if len(set(self.topics)) != len(self.topics):
            raise RecordingError(f"parameter topics names a topic twice: {list(self.topics)}")
        for topic in self.topics:
            msgtype_for(topic)  # RecordingError for a topic outside the contract
        if self.chunk_size_bytes < 1024:
            raise RecordingError(
                f"parameter chunk_size must be >= 1024 bytes, got {self.chunk_size_bytes}"
            )
        if not self.flush_period_s >= 0:
            raise RecordingError(
                f"parameter flush_period_s must be >= 0 (0: no timed flush), "
                f"got {self.flush_period_s}"
            )
        if self.history_depth < 1:
            raise RecordingError(f"parameter history_depth must be >= 1, got {self.history_depth}")


def offered_qos(profile: QoSProfile) -> OfferedQos:
    """A publisher's QoS (from the graph) in rosbag2's words."""

    def word(policy: Any) -> str:
        return policy.name.lower()

    def ns(duration: Any) -> int:
        return min(INFINITE_NS, max(0, int(duration.nanoseconds)))

    return OfferedQos(
        history=word(profile.history),
        depth=int(profile.depth),
        reliability=word(profile.reliability),
        durability=word(profile.durability),
        deadline_ns=ns(profile.deadline),
        lifespan_ns=ns(profile.lifespan),
        liveliness=word(profile.liveliness),
        liveliness_lease_duration_ns=ns(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def refuse_parameter_changes(node: Node, reason: str) -> None:
    """Refuse every later change of ``node``'s parameters (use_sim_time aside)."""

    def on_set_parameters(params: list[Parameter]) -> SetParametersResult:
        names = [p.name for p in params if p.name != "use_sim_time"]
        if names:
            return SetParametersResult(successful=False, reason=f"{reason} ({', '.join(names)})")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set_parameters)


def _subscription_qos(topic: str, depth: int) -> QoSProfile:
    spec = itf.qos_for(topic)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL if spec.transient_local else DurabilityPolicy.VOLATILE
        ),
        liveliness=LivelinessPolicy.AUTOMATIC,
    )


class Recorder(Node):
    """Records the graph's topics to MCAP; `close` finalises the file."""

    def __init__(self, *, parameter_overrides: Sequence[Parameter] | None = None) -> None:
        super().__init__("lpre_recorder", parameter_overrides=list(parameter_overrides or []))
        self.settings = self._declare_settings()
        self._writer = BagWriter(
            self.settings.output,
            chunk_size=self.settings.chunk_size_bytes,
            overwrite=self.settings.overwrite,
            library=f"lpre_plant.recording.recorder_node {__version__}",
            custom_data={"lpre_log_time": "simulation time", "lpre_recorder": __version__},
        )
        key = node_key()
        if key is not None:
            self._writer.add_metadata(RUN_METADATA, {RUN_KEY_FIELD: key.hex()})
        self.received: dict[str, int] = dict.fromkeys(self.settings.topics, 0)
        #: Messages logged at their receive time, per topic and cause (no usable stamp).
        self.fallbacks: dict[str, dict[str, int]] = {}
        self.clock_ns: int | None = None  # the newest usable /clock
        self.last_log_ns = 0
        for topic in self.settings.topics:
            msgtype = msgtype_for(topic)
            self.create_subscription(
                _MESSAGE_CLASSES[msgtype],
                topic,
                partial(self.on_message, topic, msgtype),
                _subscription_qos(topic, self.settings.history_depth),
                raw=True,
            )
        if self.settings.flush_period_s > 0:
            self.create_timer(self.settings.flush_period_s, self.on_flush_timer)
        refuse_parameter_changes(self, "recorder parameters are fixed while recording")
        self.get_logger().info(
            f"recording {len(self.settings.topics)} topics to {self.settings.output}"
        )

    def _declare_settings(self) -> RecorderSettings:
        default = RecorderSettings(output=Path("unset.mcap"))
        output = self.declare_parameter("output", "").value
        topics = self.declare_parameter("topics", list(default.topics)).value
        chunk = self.declare_parameter("chunk_size", default.chunk_size_bytes).value
        flush = self.declare_parameter("flush_period_s", default.flush_period_s).value
        depth = self.declare_parameter("history_depth", default.history_depth).value
        overwrite = self.declare_parameter("overwrite", default.overwrite).value
        declare_run_mode(self)
        if not output:
            raise ParameterError("parameter output is required: the .mcap file to write")
        try:
            return RecorderSettings(
                output=Path(output),
                topics=tuple(topics),
                chunk_size_bytes=int(chunk),
                flush_period_s=float(flush),
                history_depth=int(depth),
                overwrite=bool(overwrite),
            )
        except RecordingError as err:  # each of its checks is of one parameter
            raise ParameterError(str(err)) from err

    @property
    def time_fallbacks(self) -> int:
        """How many messages were logged at their receive time."""
        return sum(sum(causes.values()) for causes in self.fallbacks.values())

    def on_message(self, topic: str, msgtype: str, raw: bytes) -> None:
        """Log one serialized message at the simulation time it holds, or at its receive time.

        The receive time is the newest /clock, else the last log time: it is
        always a time the writer takes, so no message stops the recording.
        """
        log_ns, cause = message_stamp(msgtype, raw)
        if log_ns is None:
            causes = self.fallbacks.setdefault(topic, {})
            if cause not in causes:  # once per topic and cause
                self.get_logger().warning(
                    f"{topic}: message without a usable stamp ({cause}); "
                    f"logged at its receive time, counted"
                )
            causes[cause] = causes.get(cause, 0) + 1
            log_ns = self.clock_ns if self.clock_ns is not None else self.last_log_ns
        elif msgtype == CLOCK_TYPE:
            self.clock_ns = log_ns if self.clock_ns is None else max(self.clock_ns, log_ns)
        self.last_log_ns = log_ns
        if not self._writer.has_topic(topic):
            self._add_topic(topic, msgtype)
        self._writer.write(topic, log_ns, raw)
        if not self.received[topic]:
            emit_event("first", topic=topic)
        self.received[topic] += 1

    def _add_topic(self, topic: str, msgtype: str) -> None:
        infos = self.get_publishers_info_by_topic(topic)
        profiles = [offered_qos(info.qos_profile) for info in infos]
        if not profiles:  # the publisher left already: say what the contract offers
            profiles = [OfferedQos.from_spec(itf.qos_for(topic))]
        hashes = {str(getattr(info, "topic_type_hash", "")) for info in infos}
        hashes.discard("")
        type_hash = hashes.pop() if len(hashes) == 1 else None
        self._writer.add_topic(topic, msgtype, profiles, type_hash)

    def on_flush_timer(self) -> None:
        if not self._writer.closed:
            self._writer.flush()

    def drain(self, pump: InputPump) -> None:
        """Take the messages still queued: spin until none came for a short while."""
        spin_until_quiet(lambda: pump.spin_once(0.02), lambda: sum(self.received.values()),
                         _DRAIN_QUIET_S, _DRAIN_MAX_S)

    def close(self) -> BagSummary:
        """Finalise the recording (metadata record, summary); idempotent."""
        if self._writer.closed:
            return self._writer.close()
        self._writer.add_metadata(
            RECORDER_METADATA,
            {"version": __version__, FALLBACKS_KEY: json.dumps(self.fallbacks, sort_keys=True)},
        )
        summary = self._writer.close()
        self.get_logger().info(
            f"wrote {summary.message_count} messages to {summary.path} "
            f"({self.time_fallbacks} logged at their receive time"
            f"{': ' + describe_fallbacks(self.fallbacks) if self.fallbacks else ''})"
        )
        return summary


def describe_fallbacks(fallbacks: Mapping[str, Mapping[str, int]]) -> str:
    """``/lpre/state: 2 out of span, 1 non-finite; ...`` of ``{topic: {cause: count}}``."""
    return "; ".join(
        f"{topic}: " + ", ".join(f"{n} {cause}" for cause, n in sorted(causes.items()))
        for topic, causes in sorted(fallbacks.items())
    )


def emit_event(event: str, **fields: object) -> None:
    """Print one JSON line ``{"event": event, ...}`` on stdout (read by tests and scripts)."""
    print(json.dumps({"event": event, **fields}), flush=True)


def _ignore_stop_signals() -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


class StopSignals:
    """From its creation on, SIGINT and SIGTERM set `asked` instead of ending the process.

    rclpy is initialised without its own handlers, so the loop that checks
    `asked` decides how to finish (finalise a file, stop publishing). The
    handlers stay until the process ends: a second signal during the
    shutdown does not interrupt it. At exit they become "ignore", because
    CPython puts the default action back while it finalises, and a signal
    landing then would kill a process that has already finished cleanly.
    """

    def __init__(self) -> None:
        self.asked = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        atexit.register(_ignore_stop_signals)

    def _on_signal(self, signum: int, frame: object) -> None:
        self.asked = True


def overrides_to_parameters(overrides: Mapping[str, Any] | None) -> list[Parameter]:
    """Parameter objects for ``{name: value}`` (the type follows the value)."""
    return [Parameter(name, value=value) for name, value in (overrides or {}).items()]


def _record(node: Recorder, stop: StopSignals) -> int:
    """Record until SIGINT or SIGTERM, take the queued messages, finalise the file."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        # every recorded topic is served from a bare wait set (about a third of
        # the executor's cost per message); timers and services by the executor
        pump = InputPump(node, executor, batch_s=_BATCH_S)
        emit_event("ready", output=str(node.settings.output), topics=list(node.settings.topics))
        while not stop.asked and rclpy.ok():
            pump.spin_once(0.1)
        node.drain(pump)
        summary = node.close()
        emit_event(
            "closed",
            output=str(summary.path),
            message_count=summary.message_count,
            counts=dict(summary.counts),
            received=node.received,
            time_fallbacks=node.time_fallbacks,
            fallbacks=node.fallbacks,
        )
    finally:
        executor.shutdown()
    return EXIT_OK


def _finalise(node: Recorder) -> int | None:
    """Close the recording: a no-op after a clean close; finalises it after an error."""
    try:
        node.close()
    except (RecordingError, OSError) as err:
        print(f"lpre_recorder: error closing the recording: {err}", file=sys.stderr)
        return EXIT_FAILED
    return None


def run(overrides: Mapping[str, Any] | None = None, ros_args: Sequence[str] | None = None) -> int:
    """Record until SIGINT or SIGTERM; return the exit status (0 ok, 1 error, 2 bad parameter).

    ``overrides`` are parameter values that win over ``ros_args`` (e.g.
    ``["--ros-args", "--params-file", "rec.yaml"]``). rclpy installs no signal
    handlers: `StopSignals` decides how the recording ends.
    """
    stop = StopSignals()
    return run_node(
        "lpre_recorder",
        partial(Recorder, parameter_overrides=overrides_to_parameters(overrides)),
        partial(_record, stop=stop),
        ["lpre_recorder", *(ros_args or [])],
        on_stop=_finalise,
        failures=(RecordingError,),
        signal_handlers=False,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m lpre_plant.recording.recorder_node [--ros-args ...]``."""
    args = list(sys.argv[1:] if argv is None else argv)
    return run(ros_args=args)


if __name__ == "__main__":
    sys.exit(main())
