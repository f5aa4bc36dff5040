"""A plant's /clock that goes back: ticks 0, 1 ms, 2 ms, ... up to --t-end-s, each
followed by a /clock `--back-s` older, one tick every --period-s of wall time; then
it waits --linger-s and leaves the graph (so the nodes' clock watchdogs stop them).

python tests/helpers/graph_clock.py [--t-end-s 1.0] [--back-s 0.5] [--period-s 0.002]
"""

from __future__ import annotations

import argparse
import time

import rclpy
from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock

from lpre_plant.graph import contract as itf

__all__ = ["clock_message", "main"]


def clock_message(t: float) -> Clock:
    ns = max(0, round(t * 1e9))
    return Clock(clock=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-end-s", type=float, default=1.0)
    ap.add_argument("--back-s", type=float, default=0.5)
    ap.add_argument("--period-s", type=float, default=0.002)
    ap.add_argument("--subscribers", type=int, default=2,
                    help="start ticking once /clock has this many subscriptions")
    ap.add_argument("--linger-s", type=float, default=0.5)
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("clock_back")
    pub = node.create_publisher(Clock, itf.TOPIC_CLOCK, itf.qos_for(itf.TOPIC_CLOCK).to_rclpy())
    while pub.get_subscription_count() < args.subscribers:
        time.sleep(0.05)
    time.sleep(0.5)  # the listeners' other subscriptions match too
    print("clock ready", flush=True)
    k, sent_back = 0, 0
    while k * 1e-3 <= args.t_end_s + 1e-12:
        t = k * 1e-3
        pub.publish(clock_message(t))
        if t >= args.back_s:
            pub.publish(clock_message(t - args.back_s))  # time going back
            sent_back += 1
        k += 1
        time.sleep(args.period_s)
    time.sleep(args.linger_s)
    print(f"clock done: {k} ticks, {sent_back} going back", flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
