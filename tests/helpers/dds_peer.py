"""A minimal rclpy process for the DDS tests: publish or listen on one vector topic.

    python tests/helpers/dds_peer.py pub [--topic /lpre/state] [--period-s 0.05]
    python tests/helpers/dds_peer.py sub [--topic /lpre/state] [--max-messages N]

Each prints JSON lines on stdout: ``ready`` once the node exists, ``msg``
per message received (sub), ``bad`` per message refused by unpack (sub) and
``done`` with the count when it ends. It ends on SIGINT/SIGTERM (the test
stops it by PID) or, for sub, after ``--max-messages``. The published values
follow `expected_values`, so the receiver's data can be checked exactly.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from collections.abc import Sequence

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray

from lpre_plant.errors import MessageError
from lpre_plant.graph import contract

TICK_S = 0.01


def expected_values(t: float, size: int) -> np.ndarray:
    """What the publisher sends at simulation time ``t``."""
    return t + 0.5 * np.arange(size)


def emit(event: str, **fields: object) -> None:
    print(json.dumps({"event": event, **fields}), flush=True)


class Talker(Node):
    def __init__(self, topic: str, period_s: float) -> None:
        super().__init__("dds_peer_talker")
        self._entry = contract.VECTOR_TOPICS[topic]
        self._pub = self.create_publisher(
            Float64MultiArray, topic, self._entry.qos.to_rclpy()
        )
        self._tick = 0
        self.sent = 0
        self.create_timer(period_s, self.on_timer)

    def on_timer(self) -> None:
        self._tick += 1
        t = self._tick * TICK_S
        values = expected_values(t, len(self._entry.names))
        self._pub.publish(contract.pack(t, values, self._entry.names))
        self.sent += 1


class Listener(Node):
    def __init__(self, topic: str) -> None:
        super().__init__("dds_peer_listener")
        self._entry = contract.VECTOR_TOPICS[topic]
        self.received = 0
        self.create_subscription(
            Float64MultiArray, topic, self.on_message, self._entry.qos.to_rclpy()
        )

    def on_message(self, msg: Float64MultiArray) -> None:
        try:
            t, values = contract.unpack(msg, self._entry.names, topic=self._entry.topic)
        except MessageError as err:
            emit("bad", error=str(err))
            return
        self.received += 1
        emit("msg", t=t, values=values.tolist())


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("role", choices=["pub", "sub"])
    parser.add_argument("--topic", default=contract.TOPIC_STATE, choices=contract.VECTOR_TOPICS)
    parser.add_argument("--period-s", type=float, default=0.05)
    parser.add_argument("--max-messages", type=int, default=0, help="sub: stop after N (0: never)")
    args = parser.parse_args(argv)

    stopping = False

    def on_signal(signum: int, frame: object) -> None:
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node: Talker | Listener
    node = Talker(args.topic, args.period_s) if args.role == "pub" else Listener(args.topic)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    emit("ready", role=args.role, domain=os.environ.get("ROS_DOMAIN_ID"))
    try:
        while not stopping and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
            if isinstance(node, Listener) and 0 < args.max_messages <= node.received:
                break
    finally:
        count = node.sent if isinstance(node, Talker) else node.received
        emit("done", role=args.role, count=count)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
