#!/usr/bin/env python3
"""CPU per received message: rclpy's executor against the bench's InputPump.

A publisher process sends N /lpre/state-sized Float64MultiArray messages at
about 1 kHz (the plant's tick) to a subscriber process, once served by
`SingleThreadedExecutor.spin_once` (one callback per wake, the executor's
wait set rebuilt each time) and once by `lpre_plant.graph.input_pump.InputPump`
(bare wait set, every queued message taken per wake). The subscriber reports
its process CPU time per message; the ratio of the two, measured in the same
run, is what the graph nodes gained. Each pair runs on a reserved ROS domain.

Usage: scripts/bench_transport.py [-n 3000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

N_VALUES = 12  # the state vector
PERIOD_S = 0.001  # the plant's tick


def qos():
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                      reliability=ReliabilityPolicy.RELIABLE)


def publisher(n: int) -> None:
    import rclpy
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node("bench_transport_pub")
    pub = node.create_publisher(Float64MultiArray, "/bench_transport", qos())
    while pub.get_subscription_count() < 1:
        time.sleep(0.01)
    time.sleep(1.0)  # let the subscriber's side match too
    msg = Float64MultiArray()
    start = time.monotonic()
    for k in range(n):
        msg.data = [float(k)] * (1 + N_VALUES)
        pub.publish(msg)
        time.sleep(max(0.0, start + (k + 1) * PERIOD_S - time.monotonic()))
    pub.wait_for_all_acked()
    node.destroy_node()
    rclpy.shutdown()


def subscriber(mode: str, n: int) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64MultiArray

    from lpre_plant.graph.input_pump import InputPump

    rclpy.init()
    node = rclpy.create_node("bench_transport_sub")
    got = [0]
    cpu0: list[float] = []

    def on_message(_msg: Float64MultiArray) -> None:
        if not got[0]:
            cpu0.append(time.process_time())
        got[0] += 1

    node.create_subscription(Float64MultiArray, "/bench_transport", on_message, qos())
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    pump = InputPump(node, executor)
    deadline = time.monotonic() + 60.0 + n * PERIOD_S
    while got[0] < n and time.monotonic() < deadline:
        if mode == "executor":
            executor.spin_once(timeout_sec=0.1)
        else:
            pump.spin_once(0.1)
    cpu = time.process_time() - cpu0[0] if cpu0 else float("nan")
    per_msg_us = 1e6 * cpu / max(got[0], 1)
    print(json.dumps({"mode": mode, "received": got[0], "cpu_us_per_msg": per_msg_us}), flush=True)
    node.destroy_node()
    rclpy.shutdown()


def one_pair(mode: str, n: int) -> dict:
    from domain_coordinator import domain_id

    with domain_id() as dom:
        env = dict(os.environ, ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        me = [sys.executable, __file__]
        sub = subprocess.Popen([*me, "--role", "sub", "--mode", mode, "-n", str(n)], env=env,
                               stdout=subprocess.PIPE, text=True)
        pub = subprocess.run([*me, "--role", "pub", "-n", str(n)], env=env, timeout=120)
        out, _ = sub.communicate(timeout=120)
        if pub.returncode != 0 or sub.returncode != 0:
            raise SystemExit(f"bench_transport: a {mode} process failed")
    result = json.loads(out.strip().splitlines()[-1])
    if result["received"] != n:
        raise SystemExit(f"bench_transport: {mode} received {result['received']} of {n}")
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=3000, help="messages per pair")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--role", choices=("pub", "sub"), help=argparse.SUPPRESS)
    ap.add_argument("--mode", choices=("executor", "pump"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role == "pub":
        publisher(args.n)
        return
    if args.role == "sub":
        subscriber(args.mode, args.n)
        return
    cost: dict[str, list[float]] = {"executor": [], "pump": []}
    for _ in range(args.repeat):
        for mode in cost:  # interleaved, so both see the same machine
            cost[mode].append(one_pair(mode, args.n)["cpu_us_per_msg"])
    ex, pu = (statistics.median(cost[m]) for m in ("executor", "pump"))
    print(f"| subscriber at 1 kHz, {args.n} messages, median of {args.repeat} | CPU per message |")
    print("|---|---|")
    print(f"| rclpy SingleThreadedExecutor.spin_once | {ex:.0f} us |")
    print(f"| lpre_plant.graph.input_pump.InputPump | {pu:.0f} us |")
    print(f"| executor / pump | {ex / pu:.1f} |")


if __name__ == "__main__":
    main()
