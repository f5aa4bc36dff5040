"""Records the owners' messages on a few vector topics of a keyed graph (every message
through node_support.VectorInput, so only what the owner signed is kept) and writes
them as JSON {topic: [[t, *values], ...]} once the /clock publisher has left, or on
SIGINT/SIGTERM (a test that knows when its publishers are done stops it by its PID:
this process may see a short-lived /clock publisher late, or never).

python tests/helpers/graph_listen.py OUT.json TOPIC [TOPIC ...] [--seconds 120]
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from lpre_plant.graph.input_pump import spin_until_quiet
from lpre_plant.graph.node_support import ClockWatchdog, VectorInput

__all__ = ["main"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("topics", nargs="+")
    ap.add_argument("--seconds", type=float, default=120.0)
    args = ap.parse_args()
    stopped: list[int] = []
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stopped.append(signum))
    node = rclpy.create_node("graph_listen")
    got: dict[str, list[list[float]]] = {t: [] for t in args.topics}
    for topic in args.topics:
        VectorInput(node, topic, lambda t, v, topic=topic: got[topic].append([t, *v.tolist()]))
    dog = ClockWatchdog(node, 0.5)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    print("listen ready", flush=True)
    t0 = time.monotonic()
    while time.monotonic() - t0 < args.seconds and not dog.stalled() and not stopped:
        ex.spin_once(timeout_sec=0.05)
    spin_until_quiet(lambda: ex.spin_once(timeout_sec=0.05),
                     lambda: sum(len(v) for v in got.values()), quiet_s=0.3, max_s=math.inf)
    with open(args.out, "w") as f:
        json.dump(got, f)
    print("listen done", flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
