"""CPU per received message: rclpy's executor against the bench's InputPump.

A publisher process sends N /lpre/state-sized Float64MultiArray messages at
about 1 kHz (the plant's tick) to a subscriber process, once served by
`SingleThreadedExecutor.spin_once` (one callback per wake, the executor's
wait set rebuilt each time) and once by `lpre_plant.graph.input_pump.InputPump`
(bare wait set, every queued message taken per wake). The subscriber reports
its process CPU time per message; the ratio of the two, measured in the same
run, is what the graph nodes gained. Each pair runs on a reserved ROS domain.

`publisher` and `subscriber` are the two processes' bodies; `transport_rows`
starts the pairs (through a caller-given command that runs one role) and
tabulates them.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import time
from collections.abc import Sequence
from typing import Any

__all__ = ["MODES", "TransportBenchmarkError", "publisher", "subscriber", "one_pair",
           "transport_rows"]

N_VALUES = 12  # the state vector
PERIOD_S = 0.001  # the plant's tick
TOPIC = "/bench_transport"
#: How the subscriber is served: rclpy's executor, or the bench's pump.
MODES = ("executor", "pump")


class TransportBenchmarkError(RuntimeError):
    """A publisher or subscriber process failed, or messages were lost."""


def _qos() -> Any:
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                      reliability=ReliabilityPolicy.RELIABLE)


def publisher(n: int) -> None:
    """Send n messages at PERIOD_S once a subscriber is matched; wait until all are acked."""
    import rclpy
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node("bench_transport_pub")
    pub = node.create_publisher(Float64MultiArray, TOPIC, _qos())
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


def subscriber(mode: str, n: int) -> dict[str, Any]:
    """Receive n messages served by `mode`; the count and the CPU per message [us]
    from the first message on."""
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

    node.create_subscription(Float64MultiArray, TOPIC, on_message, _qos())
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
    result = {"mode": mode, "received": got[0], "cpu_us_per_msg": per_msg_us}
    node.destroy_node()
    rclpy.shutdown()
    return result


def one_pair(role_command: Sequence[str], mode: str, n: int) -> dict[str, Any]:
    """One subscriber (`mode`) and one publisher process on a reserved domain;
    `role_command` + ["--role", "pub"|"sub", ...] runs one role. The subscriber's
    result (its last stdout line, JSON)."""
    from domain_coordinator import domain_id

    with domain_id() as dom:
        env = dict(os.environ, ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        me = list(role_command)
        sub = subprocess.Popen([*me, "--role", "sub", "--mode", mode, "-n", str(n)], env=env,
                               stdout=subprocess.PIPE, text=True)
        pub = subprocess.run([*me, "--role", "pub", "-n", str(n)], env=env, timeout=120)
        out, _ = sub.communicate(timeout=120)
        if pub.returncode != 0 or sub.returncode != 0:
            raise TransportBenchmarkError(f"bench_transport: a {mode} process failed")
    result = json.loads(out.strip().splitlines()[-1])
    if result["received"] != n:
        raise TransportBenchmarkError(
            f"bench_transport: {mode} received {result['received']} of {n}")
    return result


def transport_rows(role_command: Sequence[str], n: int, repeat: int) -> list[str]:
    """The benchmark's markdown table: medians over `repeat` interleaved pairs per mode."""
    cost: dict[str, list[float]] = {mode: [] for mode in MODES}
    for _ in range(repeat):
        for mode in cost:  # interleaved, so both see the same machine
            cost[mode].append(one_pair(role_command, mode, n)["cpu_us_per_msg"])
    ex, pu = (statistics.median(cost[m]) for m in MODES)
    return [
        f"| subscriber at 1 kHz, {n} messages, median of {repeat} | CPU per message |",
        "|---|---|",
        f"| rclpy SingleThreadedExecutor.spin_once | {ex:.0f} us |",
        f"| lpre_plant.graph.input_pump.InputPump | {pu:.0f} us |",
        f"| executor / pump | {ex / pu:.1f} |",
    ]
