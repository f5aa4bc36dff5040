"""Player node: republishes a recording, paced by its simulation time.

A message logged or stamped outside the plausible span (0 <= t <= 1e6 s) is
skipped and counted (``skipped`` in the ``ready`` event), so one far-future
stamp cannot make the replay wait for years. A truncated or damaged file is
refused (exit 1, one line); replay its `scripts/bag_recover.py` copy.

It publishes the recorded (serialized) messages of all or some topics in
log-time order (ties in file order), each with the QoS its recording says
the original publishers offered (reliability and durability, so
/lpre/reference is latched again) and the contract's history depth. The
pace follows the log times: a message logged ``dt`` of simulation time after
the first goes out ``dt / rate`` of wall time after it; ``rate`` 0 publishes
as fast as possible. With ``clock`` it publishes /clock itself, a Clock at
each new log time just before the messages of that time (the recorded /clock
is then not replayed); without it, a recorded /clock is replayed like any
other selected topic. With ``loop`` it starts over at the end until stopped.

Replay-in-the-loop, e.g. a controller driven by recorded plant data:
``scripts/replay.py RUN.mcap --topics /lpre/state /lpre/reference --clock
--wait-for-subscribers 1``.

Parameters (``--ros-args --params-file FILE`` or ``-p name:=value``):

* ``input`` (string, required): the recording;
* ``topics`` (string array): topics to replay, default every recorded topic;
* ``clock`` (bool, default false): publish /clock from the log times;
* ``rate`` (double, default 1.0): simulation seconds per wall second, 0 = as fast as possible;
* ``loop`` (bool, default false): replay again and again until stopped;
* ``wait_for_subscribers`` (int, default 0): before playing, wait until every
  publisher has this many subscriptions, at most ``wait_timeout_s`` (default 10);
* ``start_delay_s`` (double, default 0): wall time to wait before the first message;
* ``linger_s`` (double, default 1.0): wall time to stay after the last message, so
  reliable deliveries complete and late subscribers still get latched topics;
* ``history_depth`` (int, default 0): publisher depth; 0 = the contract's, raised
  for volatile topics to hold the whole replay (see `publisher_qos`);
* ``mode`` (string, lockstep | realtime): the graph's run mode, checked as in every node.

A bad one ends the node at once with one line on stderr and exit status 2.

Run: python -m lpre_plant.recording.player_node --ros-args -p input:=run.mcap -p rate:=2.0
Prints JSON lines on stdout: ``ready``, ``pass_done`` per pass, ``done``.
"""

from __future__ import annotations

import importlib
import sys
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from lpre_plant.errors import ParameterError, RecordingError
from lpre_plant.graph import contract as itf
from lpre_plant.graph.node_support import EXIT_OK, declare_run_mode, run_node
from lpre_plant.recording.cdr import message_stamp
from lpre_plant.recording.layout import MAX_PLAUSIBLE_TIME_NS, MAX_PLAUSIBLE_TIME_S
from lpre_plant.recording.qos import OfferedQos
from lpre_plant.recording.reader import RawMessage, iter_raw, read_info
from lpre_plant.recording.recorder_node import (
    StopSignals,
    emit_event,
    overrides_to_parameters,
    refuse_parameter_changes,
)

__all__ = ["Player", "PlayerSettings", "PassStats", "main", "publisher_qos", "run",
           "wait_acked"]

_NS_PER_S = 1_000_000_000
_DEFAULT_DEPTH = 100
_MAX_DEPTH = 100_000
# A publisher sees a new subscription before that subscription has matched the
# publisher (each pair of endpoints on its own); what is sent in between a volatile
# subscriber never gets. So after the wait for subscribers, wait this much longer [s].
# 0.3 s was not enough on a loaded machine: 2 of 55 test replays lost the first
# messages of some topics.
_MATCH_SETTLE_S = 1.0
# Waits shorter than this [s] sleep instead of spinning: a spin_once with a short
# timeout came back late enough to slow a 5x replay of 10 ms ticks by 18 %.
_SPIN_RESOLUTION_S = 0.003
# In as-fast-as-possible mode, serve the node's own events every so many messages.
_SPIN_EVERY = 100
# Longest wait [s] at the end (also when stopped) for the subscribers to
# acknowledge what was published: destroying a writer drops what a lagging
# reader has not yet received. Inside the 5 s a SIGINT is usually given.
_ACK_TIMEOUT_S = 2.0
_RELIABILITY = {
    "reliable": ReliabilityPolicy.RELIABLE,
    "best_effort": ReliabilityPolicy.BEST_EFFORT,
}
_DURABILITY = {
    "transient_local": DurabilityPolicy.TRANSIENT_LOCAL,
    "volatile": DurabilityPolicy.VOLATILE,
}


@dataclass(frozen=True)
class PlayerSettings:
    """The player's parameters, checked."""

    input: Path
    topics: tuple[str, ...] = ()
    clock: bool = False
    rate: float = 1.0
    loop: bool = False
    wait_for_subscribers: int = 0
    wait_timeout_s: float = 10.0
    start_delay_s: float = 0.0
    linger_s: float = 1.0
    history_depth: int = 0

    def __post_init__(self) -> None:
        if not self.input.is_file():
            raise RecordingError(f"parameter input: no recording at {str(self.input)!r}")
        if len(set(self.topics)) != len(self.topics):
            raise RecordingError(f"parameter topics names a topic twice: {list(self.topics)}")
        checks = {
            "rate": self.rate,
            "wait_for_subscribers": self.wait_for_subscribers,
            "wait_timeout_s": self.wait_timeout_s,
            "start_delay_s": self.start_delay_s,
            "linger_s": self.linger_s,
            "history_depth": self.history_depth,
        }
        for name, value in checks.items():
            if not value >= 0:  # also refuses NaN
                raise RecordingError(f"parameter {name} must be >= 0, got {value}")


@dataclass(frozen=True)
class PassStats:
    """One pass over the recording: messages published per topic and wall time [s]."""

    published: Mapping[str, int]
    clock_published: int
    wall_s: float
    sim_span_s: float


def publisher_qos(
    topic: str, recorded: Sequence[OfferedQos], depth_override: int = 0, messages: int = 0
) -> QoSProfile:
    """The QoS to republish ``topic`` (``messages`` of it) with.

    Reliability and durability of the first recorded profile (the contract's,
    or reliable volatile, when the recording has none or an unusable word).
    Depth ``depth_override``, else the contract's (100 outside the contract),
    raised for a volatile topic to hold the whole replay (at most
    `_MAX_DEPTH`): a fast replay outruns the acknowledgements, and a
    keep-last writer drops unacknowledged samples when its history is full.
    A latched topic keeps its depth, so a late subscriber gets the last value.
    """
    contract = itf.qos_for(topic) if _in_contract(topic) else None
    reliability = ReliabilityPolicy.RELIABLE
    durability = (
        DurabilityPolicy.TRANSIENT_LOCAL
        if contract is not None and contract.transient_local
        else DurabilityPolicy.VOLATILE
    )
    if recorded:
        reliability = _RELIABILITY.get(recorded[0].reliability, reliability)
        durability = _DURABILITY.get(recorded[0].durability, durability)
    depth = depth_override or (contract.depth if contract is not None else _DEFAULT_DEPTH)
    if not depth_override and durability == DurabilityPolicy.VOLATILE:
        depth = max(depth, min(messages, _MAX_DEPTH))
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability, durability=durability
    )


def wait_acked(publishers: Sequence[Publisher], timeout_s: float) -> None:
    """Until every matched reliable subscriber of ``publishers`` acknowledged
    everything published (all publishers at once), at most ``timeout_s``."""
    pending = list(publishers)
    deadline = time.monotonic() + timeout_s
    while pending and time.monotonic() < deadline:
        pending = [p for p in pending if not p.wait_for_all_acked(Duration(seconds=0.002))]


def _in_contract(topic: str) -> bool:
    return topic == itf.TOPIC_CLOCK or topic in itf.VECTOR_TOPICS


def _message_class(msgtype: str) -> type:
    package, namespace, name = msgtype.split("/") if msgtype.count("/") == 2 else ("", "", "")
    try:
        return getattr(importlib.import_module(f"{package}.{namespace}"), name)
    except (ImportError, AttributeError, ValueError) as err:
        raise RecordingError(f"cannot import the message type {msgtype!r}: {err}") from err


def _plausible(message: RawMessage) -> bool:
    """A message whose log time and stamp are within the plausible span."""
    if not 0 <= message.log_time_ns <= MAX_PLAUSIBLE_TIME_NS:
        return False
    return message_stamp(message.msgtype, message.data)[1] != "out of span"


def _clock_message(ns: int) -> Clock:
    return Clock(clock=Time(sec=ns // _NS_PER_S, nanosec=ns % _NS_PER_S))


class Player(Node):
    """Republishes a recording; `play_pass` plays it once."""

    def __init__(self, *, parameter_overrides: Sequence[Parameter] | None = None) -> None:
        super().__init__("lpre_player", parameter_overrides=list(parameter_overrides or []))
        self.settings = self._declare_settings()
        info = read_info(self.settings.input, allow_truncated=False)
        recorded = list(info.channels)
        topics = list(self.settings.topics) or recorded
        missing = [t for t in topics if t not in info.channels]
        if missing:
            raise RecordingError(
                f"{self.settings.input.name} has no topic {', '.join(missing)}; "
                f"it holds: {', '.join(recorded) or 'no topics'}"
            )
        if self.settings.clock and itf.TOPIC_CLOCK in topics:
            topics.remove(itf.TOPIC_CLOCK)  # /clock comes from the log times instead
        self.topics = tuple(topics)
        recorded_messages = list(iter_raw(self.settings.input, self.topics))
        self.messages = sorted(
            (m for m in recorded_messages if _plausible(m)), key=lambda m: m.log_time_ns
        )
        #: Messages left out: log time or stamp outside 0 <= t <= 1e6 s (no wait for years).
        self.skipped = len(recorded_messages) - len(self.messages)
        if self.skipped:
            self.get_logger().warning(
                f"skipping {self.skipped} messages stamped or logged outside 0 <= t <= "
                f"{MAX_PLAUSIBLE_TIME_S:g} s"
            )
        counts = Counter(m.topic for m in self.messages)
        depth = self.settings.history_depth
        self.publishers_: dict[str, Publisher] = {}
        for topic in self.topics:
            channel = info.channels[topic]
            self.publishers_[topic] = self.create_publisher(
                _message_class(channel.msgtype),
                topic,
                publisher_qos(topic, channel.offered_qos, depth, counts[topic]),
            )
        self.clock_publisher: Publisher | None = None
        if self.settings.clock:
            ticks = len({m.log_time_ns for m in self.messages})
            self.clock_publisher = self.create_publisher(
                Clock,
                itf.TOPIC_CLOCK,
                publisher_qos(itf.TOPIC_CLOCK, (), depth, ticks),
            )
        refuse_parameter_changes(self, "player parameters are fixed while playing")
        self.get_logger().info(
            f"replaying {len(self.messages)} messages on {len(self.topics)} topics from "
            f"{self.settings.input} at rate {self.settings.rate or 'as fast as possible'}"
            + (" with /clock" if self.clock_publisher else "")
        )

    def _declare_settings(self) -> PlayerSettings:
        input_path = self.declare_parameter("input", "").value
        topics = self.declare_parameter("topics", Parameter.Type.STRING_ARRAY).value
        values = {
            name: self.declare_parameter(name, default).value
            for name, default in (
                ("clock", False),
                ("rate", 1.0),
                ("loop", False),
                ("wait_for_subscribers", 0),
                ("wait_timeout_s", 10.0),
                ("start_delay_s", 0.0),
                ("linger_s", 1.0),
                ("history_depth", 0),
            )
        }
        declare_run_mode(self)
        if not input_path:
            raise ParameterError("parameter input is required: the .mcap recording to replay")
        try:
            return PlayerSettings(
                input=Path(input_path),
                topics=tuple(topics or ()),
                clock=bool(values["clock"]),
                rate=float(values["rate"]),
                loop=bool(values["loop"]),
                wait_for_subscribers=int(values["wait_for_subscribers"]),
                wait_timeout_s=float(values["wait_timeout_s"]),
                start_delay_s=float(values["start_delay_s"]),
                linger_s=float(values["linger_s"]),
                history_depth=int(values["history_depth"]),
            )
        except RecordingError as err:  # each of its checks is of one parameter
            raise ParameterError(str(err)) from err

    def all_publishers(self) -> list[Publisher]:
        extra = [self.clock_publisher] if self.clock_publisher is not None else []
        return [*self.publishers_.values(), *extra]

    def wait_for_subscribers(
        self, executor: SingleThreadedExecutor, stopped: Callable[[], bool]
    ) -> None:
        """Spin until every publisher has ``wait_for_subscribers`` subscriptions
        (then a short settling time, so the subscriptions match the publishers too).

        Raises RecordingError after ``wait_timeout_s``, naming the topics short of them.
        """
        wanted = self.settings.wait_for_subscribers
        deadline = time.monotonic() + self.settings.wait_timeout_s
        while not stopped():
            short = [
                p.topic_name for p in self.all_publishers() if p.get_subscription_count() < wanted
            ]
            if not short:
                self.spin_for(executor, _MATCH_SETTLE_S if wanted else 0.0, stopped)
                return
            if time.monotonic() > deadline:
                raise RecordingError(
                    f"no {wanted} subscriber(s) within {self.settings.wait_timeout_s} s on "
                    f"{', '.join(short)}"
                )
            executor.spin_once(timeout_sec=0.02)

    def spin_for(
        self, executor: SingleThreadedExecutor, seconds: float, stopped: Callable[[], bool]
    ) -> None:
        """Serve the node's events for ``seconds`` of wall time (or until stopped)."""
        self._spin_until(executor, time.monotonic() + seconds, stopped)

    @staticmethod
    def _spin_until(
        executor: SingleThreadedExecutor, wall: float, stopped: Callable[[], bool]
    ) -> None:
        while not stopped():
            remaining = wall - time.monotonic()
            if remaining <= 0:
                return
            if remaining < _SPIN_RESOLUTION_S:
                time.sleep(remaining)  # spin_once overshoots short timeouts
                return
            executor.spin_once(timeout_sec=min(remaining - _SPIN_RESOLUTION_S, 0.05))

    def play_pass(self, executor: SingleThreadedExecutor, stopped: Callable[[], bool]) -> PassStats:
        """Publish the selected messages once, paced by ``rate``."""
        published = dict.fromkeys(self.topics, 0)
        clock_published = 0
        last_clock_ns = -1
        rate = self.settings.rate
        start_wall = time.monotonic()
        first_ns = self.messages[0].log_time_ns if self.messages else 0
        for index, msg in enumerate(self.messages):
            if rate > 0:
                due = start_wall + (msg.log_time_ns - first_ns) / _NS_PER_S / rate
                self._spin_until(executor, due, stopped)
            elif index % _SPIN_EVERY == 0:
                executor.spin_once(timeout_sec=0)
            if stopped():
                break
            if self.clock_publisher is not None and msg.log_time_ns > last_clock_ns:
                self.clock_publisher.publish(_clock_message(msg.log_time_ns))
                last_clock_ns = msg.log_time_ns
                clock_published += 1
            self.publishers_[msg.topic].publish(msg.data)
            published[msg.topic] += 1
        span = (self.messages[-1].log_time_ns - first_ns) / _NS_PER_S if self.messages else 0.0
        return PassStats(published, clock_published, time.monotonic() - start_wall, span)


def _play(node: Player, stop: StopSignals) -> int:
    """Wait for the subscribers, replay (again and again with ``loop``), linger."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)

    def stopped() -> bool:
        return stop.asked or not rclpy.ok()

    try:
        emit_event(
            "ready",
            input=str(node.settings.input),
            topics=list(node.topics),
            clock=node.clock_publisher is not None,
            messages=len(node.messages),
            skipped=node.skipped,
        )
        node.wait_for_subscribers(executor, stopped)
        node.spin_for(executor, node.settings.start_delay_s, stopped)
        passes = 0
        while not stopped():
            stats = node.play_pass(executor, stopped)
            passes += 1
            emit_event(
                "pass_done",
                index=passes,
                published=dict(stats.published),
                clock=stats.clock_published,
                wall_s=stats.wall_s,
                sim_span_s=stats.sim_span_s,
            )
            if not node.settings.loop or not node.messages:
                break
        wait_acked(node.all_publishers(), _ACK_TIMEOUT_S)
        node.spin_for(executor, node.settings.linger_s, stopped)
        emit_event("done", passes=passes)
    finally:
        executor.shutdown()
    return EXIT_OK


def run(overrides: Mapping[str, Any] | None = None, ros_args: Sequence[str] | None = None) -> int:
    """Replay as the parameters say; return the exit status (0 ok, 1 error, 2 bad parameter).

    ``overrides`` are parameter values that win over ``ros_args``. rclpy
    installs no signal handlers: `StopSignals` decides how the replay ends.
    """
    stop = StopSignals()
    return run_node(
        "lpre_player",
        partial(Player, parameter_overrides=overrides_to_parameters(overrides)),
        partial(_play, stop=stop),
        ["lpre_player", *(ros_args or [])],
        failures=(RecordingError,),
        signal_handlers=False,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m lpre_plant.recording.player_node [--ros-args ...]``."""
    return run(ros_args=list(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
