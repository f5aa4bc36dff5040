"""Publisher and listener processes for the recording tests.

    python tests/helpers/recording_peer.py pub --ticks N [--subscribers 1] [--exit-when-done]
    python tests/helpers/recording_peer.py sub [--topics T ...]

``pub`` publishes the latched /lpre/reference once at start, waits until its
publishers of the ``--match`` topics (default: all but the reference) have
``--subscribers`` subscriptions each and ``--settle-s`` more, then publishes
``--ticks`` lockstep-like ticks: /clock, /lpre/state and /lpre/outputs every
tick, /lpre/valve_sections_cmd every 10th, with the values of
`expected_values`, one tick every ``--period-s`` of wall time (a burst of 3
or 4 messages, as a lockstep plant sends), then waits until the subscribers
have acknowledged everything. It prints
``ready``, ``done`` (with the counts per topic) and, unless
``--exit-when-done``, stays alive (holding the latched reference) until
SIGINT/SIGTERM.

``sub`` prints ``ready`` once subscribed and a ``msg`` line per message:
topic, ``t`` (data[0] or the clock value), the vector values and the
monotonic arrival time ``wall``; ``done`` with the count when stopped.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from lpre_plant.graph import contract as itf
from lpre_plant.graph.input_pump import spin_until_quiet
from lpre_plant.recording.player_node import wait_acked
from lpre_plant.recording.recorder_node import StopSignals

__all__ = [
    "HOSTILE_FALLBACK",
    "REFERENCE_T_S",
    "SECTIONS_EVERY",
    "STREAM_TOPICS",
    "T0_S",
    "TICK_S",
    "clock_message",
    "expected_counts",
    "expected_values",
    "hostile_messages",
    "main",
    "tick_time",
]

T0_S = 1.5
TICK_S = 0.001
SECTIONS_EVERY = 10
REFERENCE_T_S = 1.25
STREAM_TOPICS = (itf.TOPIC_STATE, itf.TOPIC_OUTPUTS, itf.TOPIC_SECTIONS_CMD)
_TOPIC_OFFSET = {topic: 10.0 * i for i, topic in enumerate(itf.VECTOR_TOPICS)}


def tick_time(k: int) -> float:
    """Simulation time of tick ``k`` [s]."""
    return T0_S + k * TICK_S


def expected_values(topic: str, t: float) -> np.ndarray:
    """What the publisher sends on vector ``topic`` at simulation time ``t``."""
    size = len(itf.VECTOR_TOPICS[topic].names)
    return _TOPIC_OFFSET[topic] + t + 0.25 * np.arange(size)


def expected_counts(ticks: int) -> dict[str, int]:
    """Messages per topic that ``pub --ticks ticks`` sends."""
    return {
        itf.TOPIC_CLOCK: ticks,
        itf.TOPIC_REFERENCE: 1,
        itf.TOPIC_STATE: ticks,
        itf.TOPIC_OUTPUTS: ticks,
        itf.TOPIC_SECTIONS_CMD: len(range(0, ticks, SECTIONS_EVERY)),
    }


def _vector_raw(data, label: str, dims: int = 1) -> bytes:
    msg = Float64MultiArray(data=[float(v) for v in data])
    msg.layout.dim = [MultiArrayDimension(label=label, size=len(data), stride=len(data))] * dims
    return serialize_message(msg)


def hostile_messages(t: float) -> dict[str, bytes]:
    """Serialized /lpre/state messages a node drops, by name: stamps of 1e300, 1e10 s,
    NaN, inf and -1, a NaN value, two dims, 5 values, wrong labels, a label that is not
    UTF-8 and bytes that are not CDR of a Float64MultiArray."""
    names = itf.STATE_NAMES
    label = itf.label_for(names)
    values = expected_values(itf.TOPIC_STATE, t)
    good = serialize_message(itf.pack(t, values, names))
    return {
        "1e300": _vector_raw([1e300, *values], label),
        "1e10": _vector_raw([1e10, *values], label),
        "nan-stamp": _vector_raw([float("nan"), *values], label),
        "inf-stamp": _vector_raw([float("inf"), *values], label),
        "negative": _vector_raw([-1.0, *values], label),
        "nan-value": _vector_raw([t, float("nan"), *values[1:]], label),
        "two-dims": _vector_raw([t, *values], label, dims=2),
        "size-5": _vector_raw([t, *values[:4]], label),
        "labels": _vector_raw([t, *values], "t," + ",".join("abcdefghijkl")),
        "not-utf8": good.replace(b"omega_H", b"\xff\xfe\xfdga_H", 1),
        "garbage": b"\x00\x01\x00\x00\xff\xff\xff\x7f",
    }


#: What the recorder logs each of `hostile_messages` at: None at its stamp, else the cause.
HOSTILE_FALLBACK = {"1e300": "out of span", "1e10": "out of span", "nan-stamp": "non-finite",
                    "inf-stamp": "non-finite", "negative": "out of span",
                    "garbage": "undecodable"}


def clock_message(t: float) -> Clock:
    ns = round(t * 1e9)
    return Clock(clock=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000))


def emit(event: str, **fields: object) -> None:
    print(json.dumps({"event": event, **fields}), flush=True)


class Talker(Node):
    def __init__(self) -> None:
        super().__init__("recording_peer_talker")
        self.pubs = {
            topic: self.create_publisher(Float64MultiArray, topic, itf.qos_for(topic).to_rclpy())
            for topic in (itf.TOPIC_REFERENCE, *STREAM_TOPICS)
        }
        self.clock_pub = self.create_publisher(
            Clock, itf.TOPIC_CLOCK, itf.qos_for(itf.TOPIC_CLOCK).to_rclpy()
        )
        self.sent = dict.fromkeys([itf.TOPIC_CLOCK, *self.pubs], 0)

    def send(self, topic: str, t: float) -> None:
        names = itf.VECTOR_TOPICS[topic].names
        self.pubs[topic].publish(itf.pack(t, expected_values(topic, t), names))
        self.sent[topic] += 1

    def tick(self, k: int) -> None:
        t = tick_time(k)
        self.clock_pub.publish(clock_message(t))
        self.sent[itf.TOPIC_CLOCK] += 1
        self.send(itf.TOPIC_STATE, t)
        self.send(itf.TOPIC_OUTPUTS, t)
        if k % SECTIONS_EVERY == 0:
            self.send(itf.TOPIC_SECTIONS_CMD, t)

    def send_hostile(self, k: int) -> None:
        """After tick ``k``: the ``k``-th of `hostile_messages`, if there is one, on /lpre/state."""
        hostile = list(hostile_messages(tick_time(k)).values())
        if k < len(hostile):
            self.pubs[itf.TOPIC_STATE].publish(hostile[k])
            self.sent[itf.TOPIC_STATE] += 1

    def matched(self, subscribers: int, topics: Sequence[str]) -> bool:
        publishers = [self.clock_pub if t == itf.TOPIC_CLOCK else self.pubs[t] for t in topics]
        return all(p.get_subscription_count() >= subscribers for p in publishers)

    def wait_acked(self, timeout_s: float = 10.0) -> None:
        """Until every subscriber acknowledged everything (all publishers at once)."""
        wait_acked([self.clock_pub, *self.pubs.values()], timeout_s)


class Listener(Node):
    def __init__(self, topics: Sequence[str]) -> None:
        super().__init__("recording_peer_listener")
        self.received = 0
        for topic in topics:
            spec = itf.qos_for(topic)
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST,
                depth=2000,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=(
                    DurabilityPolicy.TRANSIENT_LOCAL
                    if spec.transient_local
                    else DurabilityPolicy.VOLATILE
                ),
            )
            msg_type = Clock if topic == itf.TOPIC_CLOCK else Float64MultiArray
            self.create_subscription(msg_type, topic, self._callback(topic), qos)

    def _callback(self, topic: str):
        def on_message(msg: Clock | Float64MultiArray) -> None:
            wall = time.monotonic()
            self.received += 1
            if isinstance(msg, Clock):
                emit("msg", topic=topic, t=msg.clock.sec + 1e-9 * msg.clock.nanosec, wall=wall)
                return
            t, values = itf.unpack(msg, itf.VECTOR_TOPICS[topic].names, topic=topic)
            emit("msg", topic=topic, t=t, values=values.tolist(), wall=wall)

        return on_message


def run_pub(args: argparse.Namespace, stopper: StopSignals,
            executor: SingleThreadedExecutor) -> int:
    node = Talker()
    executor.add_node(node)
    node.send(itf.TOPIC_REFERENCE, REFERENCE_T_S)
    emit("ready", role="pub")
    deadline = time.monotonic() + args.match_timeout_s
    while not node.matched(args.subscribers, args.match):
        if stopper.asked or time.monotonic() > deadline:
            emit("unmatched", role="pub")
            node.destroy_node()
            return 3
        executor.spin_once(timeout_sec=0.02)
    # The publisher side sees the match first; give the subscriber side time to match too,
    # or a volatile subscriber misses the first messages.
    time.sleep(args.settle_s)
    start = time.monotonic()
    for k in range(args.ticks):
        node.tick(k)
        if args.hostile:
            node.send_hostile(k)
        time.sleep(max(0.0, start + (k + 1) * args.period_s - time.monotonic()))
    node.wait_acked()
    emit("done", role="pub", sent=node.sent, publish_s=time.monotonic() - start)
    while not args.exit_when_done and not stopper.asked:
        executor.spin_once(timeout_sec=0.05)
    node.destroy_node()
    return 0


def drain(node: Listener, executor: SingleThreadedExecutor) -> None:
    """Asked to stop, take what is still queued: what is in the reader's history
    was delivered. Within the 5 s the tests give a SIGINT."""
    spin_until_quiet(lambda: executor.spin_once(timeout_sec=0.05), lambda: node.received,
                     quiet_s=0.5, max_s=4.0)


def run_sub(args: argparse.Namespace, stopper: StopSignals,
            executor: SingleThreadedExecutor) -> int:
    node = Listener(args.topics)
    executor.add_node(node)
    emit("ready", role="sub")
    while not stopper.asked:
        executor.spin_once(timeout_sec=0.05)
    drain(node, executor)
    emit("done", role="sub", count=node.received)
    node.destroy_node()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("role", choices=["pub", "sub"])
    parser.add_argument("--ticks", type=int, default=100)
    parser.add_argument("--period-s", type=float, default=0.0005, help="wall time per tick")
    parser.add_argument("--subscribers", type=int, default=1)
    parser.add_argument("--match-timeout-s", type=float, default=20.0)
    parser.add_argument("--settle-s", type=float, default=1.0, help="pub: wait after the match")
    parser.add_argument(
        "--match",
        nargs="+",
        default=[itf.TOPIC_CLOCK, *STREAM_TOPICS],
        help="pub: topics whose subscriptions to wait for",
    )
    parser.add_argument("--exit-when-done", action="store_true")
    parser.add_argument("--hostile", action="store_true",
                        help="pub: also one of hostile_messages on /lpre/state per tick")
    parser.add_argument(
        "--topics", nargs="+", default=[itf.TOPIC_CLOCK, itf.TOPIC_REFERENCE, *STREAM_TOPICS]
    )
    args = parser.parse_args(argv)
    stopper = StopSignals()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    executor = SingleThreadedExecutor()
    try:
        return (
            run_pub(args, stopper, executor)
            if args.role == "pub"
            else run_sub(args, stopper, executor)
        )
    finally:
        executor.shutdown()
        rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
