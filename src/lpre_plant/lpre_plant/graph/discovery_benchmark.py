"""How long a new participant takes to see a publisher that was on the domain before it.

The launcher's foreign-publisher watch and every node of a run join a domain where a
foreign publisher may already be (publishers.DISCOVERY_SETTLE_S). A publisher process
sends a small message every 50 ms; then, round after round, `k` probe processes start
at once (as a run's nodes do) and each reports, from the creation of its node, when its
graph first lists the publisher and when its first message arrives. Each run has a
reserved ROS domain.

`publisher` and `probe` are the two processes' bodies; `discovery_rows` starts them
(through a caller-given command that runs one role) and tabulates the times.
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import time
from collections.abc import Sequence
from typing import Any

__all__ = ["DiscoveryBenchmarkError", "discovery_rows", "probe", "publisher"]

TOPIC = "/bench_discovery"
PUBLISHER_NODE = "bench_discovery_pub"
PERIOD_S = 0.05  # the publisher's message period
PROBE_TIMEOUT_S = 15.0  # a probe that saw nothing by then reports null


class DiscoveryBenchmarkError(RuntimeError):
    """A process of the benchmark failed."""


def publisher() -> None:
    """Publish on TOPIC every PERIOD_S until SIGINT/SIGTERM."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Float64MultiArray

    stop: list[int] = []
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    node = rclpy.create_node(PUBLISHER_NODE)
    pub = node.create_publisher(Float64MultiArray, TOPIC, 10)
    print("ready", flush=True)
    msg = Float64MultiArray(data=[0.0] * 13)
    while not stop:
        pub.publish(msg)
        time.sleep(PERIOD_S)
    node.destroy_node()
    rclpy.shutdown()


def probe() -> dict[str, Any]:
    """Seconds from this node's creation until its graph lists the publisher
    (``seen_s``) and until its first message (``message_s``); None: not by the timeout."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node("bench_discovery_probe")
    t0 = time.monotonic()
    got: dict[str, float | None] = {"seen_s": None, "message_s": None}

    def on_message(_msg: Float64MultiArray) -> None:
        if got["message_s"] is None:
            got["message_s"] = time.monotonic() - t0

    node.create_subscription(Float64MultiArray, TOPIC, on_message, 10)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while time.monotonic() - t0 < PROBE_TIMEOUT_S and None in got.values():
        executor.spin_once(timeout_sec=0.01)
        if got["seen_s"] is None and any(i.node_name == PUBLISHER_NODE for i in
                                         node.get_publishers_info_by_topic(TOPIC)):
            got["seen_s"] = time.monotonic() - t0
    node.destroy_node()
    rclpy.shutdown()
    return got


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def measure(role_command: Sequence[str], k: int, rounds: int) -> list[dict[str, Any]]:
    """`rounds` rounds of `k` probes started at once against one publisher that was
    there first; every probe's result."""
    from domain_coordinator import domain_id

    results: list[dict[str, Any]] = []
    with domain_id() as dom:
        env = dict(os.environ, ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                   RMW_IMPLEMENTATION="rmw_fastrtps_cpp")
        me = list(role_command)
        pub = subprocess.Popen([*me, "--role", "pub"], env=env, stdout=subprocess.PIPE,
                               text=True)
        try:
            if pub.stdout is None or pub.stdout.readline().strip() != "ready":
                raise DiscoveryBenchmarkError("bench_discovery: the publisher did not start")
            time.sleep(1.0)  # it is there before anyone else
            for _ in range(rounds):
                probes = [subprocess.Popen([*me, "--role", "probe"], env=env,
                                           stdout=subprocess.PIPE, text=True)
                          for _ in range(k)]
                for p in probes:
                    out, _ = p.communicate(timeout=PROBE_TIMEOUT_S + 60)
                    if p.returncode != 0:
                        raise DiscoveryBenchmarkError("bench_discovery: a probe failed")
                    results.append(json.loads(out.strip().splitlines()[-1]))
        finally:
            _stop(pub)
    return results


def _quantiles(values: list[float]) -> str:
    if not values:
        return "| - | - | - | - |"
    v = sorted(values)
    p90 = v[min(len(v) - 1, int(0.9 * len(v)))]
    return f"| {v[0]:.2f} | {statistics.median(v):.2f} | {p90:.2f} | {v[-1]:.2f} |"


def discovery_rows(role_command: Sequence[str], k: int, rounds: int) -> list[str]:
    """The benchmark's markdown table (seconds from each probe's node creation)."""
    results = measure(role_command, k, rounds)
    rows = [f"| {len(results)} probes, {k} at a time, after the publisher | min | median "
            "| p90 | max | not by 15 s |", "|---|---|---|---|---|---|"]
    for key, what in (("seen_s", "the graph lists the publisher"),
                      ("message_s", "first message received")):
        values = [r[key] for r in results if r[key] is not None]
        rows.append(f"| {what} {_quantiles(values)} {len(results) - len(values)} |")
    return rows
