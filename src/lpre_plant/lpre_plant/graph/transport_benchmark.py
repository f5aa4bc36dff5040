"""CPU per message: rclpy's executor against the bench's InputPump, message objects
against the wire form (graph.wire).

A publisher process sends N signed /lpre/state messages at about 1 kHz (the plant's
tick) to a subscriber process, which runs every message through the admission check
(graph.admission, the run's key) as the graph's nodes do. Three ways, interleaved:

* ``executor``: message objects, the subscriber served by rclpy's
  `SingleThreadedExecutor.spin_once` (one callback per wake, the wait set rebuilt);
* ``pump``: message objects, served by `lpre_plant.graph.input_pump.InputPump` (bare
  wait set, every queued message taken per wake);
* ``wire``: the pump, and the serialized bytes on both sides (`graph.wire`: the
  publisher sends `encode_vector`'s bytes, the subscriber takes them raw), as the
  graph's nodes do now.

The subscriber reports its process CPU time per message, the publisher its CPU time per
publish (the packing and signing included); each pair runs on a reserved ROS domain.
`publisher` and `subscriber` are the two processes' bodies; `transport_rows` starts the
pairs (through a caller-given command that runs one role) and tabulates them.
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

PERIOD_S = 0.001  # the plant's tick
TOPIC = "/lpre/state"  # its names, owner and range checks; on a reserved domain
OWNER = "lpre_plant"
KEY = bytes(range(32))  # a fixed key: both processes check with it
#: How the messages go: rclpy's executor with message objects, the bench's pump with
#: message objects, the pump with the serialized bytes (the graph's nodes now).
MODES = ("executor", "pump", "wire")


class TransportBenchmarkError(RuntimeError):
    """A publisher or subscriber process failed, or messages were lost."""


def _qos() -> Any:
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                      reliability=ReliabilityPolicy.RELIABLE)


def _check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")


def publisher(mode: str, n: int) -> dict[str, Any]:
    """Send n signed state messages at PERIOD_S once a subscriber is matched (bytes in
    mode "wire", message objects otherwise); wait until all are acked. The CPU time per
    publish [us], packing and signing included."""
    import numpy as np
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from lpre_plant.graph import authentication as auth
    from lpre_plant.graph import contract as itf
    from lpre_plant.graph.wire import encode_vector

    _check_mode(mode)
    rclpy.init()
    node = rclpy.create_node("bench_transport_pub")
    pub = node.create_publisher(Float64MultiArray, TOPIC, _qos())
    while pub.get_subscription_count() < 1:
        time.sleep(0.01)
    time.sleep(1.0)  # let the subscriber's side match too
    x = np.linspace(0.5, 1.5, len(itf.STATE_NAMES))
    cpu = 0.0
    start = time.monotonic()
    for k in range(n):
        c0 = time.process_time()
        t = k * PERIOD_S
        if mode == "wire":
            label, data = itf.packed_data(t, x, itf.STATE_NAMES)
            code = auth.mac_label(OWNER, auth.message_code(KEY, TOPIC, OWNER, label, data))
            pub.publish(encode_vector(label, data, code))
        else:
            pub.publish(auth.sign(itf.pack(t, x, itf.STATE_NAMES), TOPIC, OWNER, KEY))
        cpu += time.process_time() - c0
        time.sleep(max(0.0, start + (k + 1) * PERIOD_S - time.monotonic()))
    pub.wait_for_all_acked()
    node.destroy_node()
    rclpy.shutdown()
    return {"mode": mode, "cpu_us_per_publish": 1e6 * cpu / n}


def subscriber(mode: str, n: int) -> dict[str, Any]:
    """Receive n messages the way `mode` says, each through the admission check; the
    count taken and the CPU per message [us] from the first message on."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64MultiArray

    from lpre_plant.graph.admission import Admission
    from lpre_plant.graph.input_pump import InputPump

    _check_mode(mode)
    rclpy.init()
    node = rclpy.create_node("bench_transport_sub")
    admission = Admission(TOPIC, KEY)
    got = [0]
    cpu0: list[float] = []

    def on_message(msg: Any) -> None:
        if not got[0]:
            cpu0.append(time.process_time())
        got[0] += 1
        admission.admit(msg)

    node.create_subscription(Float64MultiArray, TOPIC, on_message, _qos(),
                             raw=mode == "wire")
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
    result = {"mode": mode, "received": got[0], "taken": admission.taken,
              "cpu_us_per_msg": 1e6 * cpu / max(got[0], 1)}
    node.destroy_node()
    rclpy.shutdown()
    return result


def one_pair(role_command: Sequence[str], mode: str, n: int) -> dict[str, Any]:
    """One subscriber and one publisher process (`mode`) on a reserved domain;
    `role_command` + ["--role", "pub"|"sub", "--mode", mode, ...] runs one role. Both
    results (each process's last stdout line, JSON), merged."""
    from domain_coordinator import domain_id

    with domain_id() as dom:
        env = dict(os.environ, ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        me = list(role_command)
        sub = subprocess.Popen([*me, "--role", "sub", "--mode", mode, "-n", str(n)], env=env,
                               stdout=subprocess.PIPE, text=True)
        pub = subprocess.run([*me, "--role", "pub", "--mode", mode, "-n", str(n)], env=env,
                             stdout=subprocess.PIPE, text=True, timeout=120)
        out, _ = sub.communicate(timeout=120)
        if pub.returncode != 0 or sub.returncode != 0:
            raise TransportBenchmarkError(f"bench_transport: a {mode} process failed")
    result = json.loads(out.strip().splitlines()[-1])
    if result["received"] != n or result["taken"] != n:
        raise TransportBenchmarkError(
            f"bench_transport: {mode} received {result['received']} of {n}, the admission "
            f"took {result['taken']}")
    result.update(json.loads(pub.stdout.strip().splitlines()[-1]))
    return result


def transport_rows(role_command: Sequence[str], n: int, repeat: int) -> list[str]:
    """The benchmark's markdown table: medians over `repeat` interleaved pairs per mode."""
    sub: dict[str, list[float]] = {mode: [] for mode in MODES}
    pub: dict[str, list[float]] = {mode: [] for mode in MODES}
    for _ in range(repeat):
        for mode in MODES:  # interleaved, so every mode sees the same machine
            res = one_pair(role_command, mode, n)
            sub[mode].append(res["cpu_us_per_msg"])
            pub[mode].append(res["cpu_us_per_publish"])
    s_med = {m: statistics.median(v) for m, v in sub.items()}
    p_med = {m: statistics.median(v) for m, v in pub.items()}
    what = {"executor": "message objects, rclpy SingleThreadedExecutor.spin_once",
            "pump": "message objects, lpre_plant.graph.input_pump.InputPump",
            "wire": "serialized bytes (graph.wire), InputPump"}
    rows = [f"| signed state messages at 1 kHz, {n} a pair, median of {repeat} pairs | "
            "subscriber CPU per message (admission included) | publisher CPU per publish |",
            "|---|---|---|"]
    rows += [f"| {what[m]} | {s_med[m]:.0f} us | {p_med[m]:.0f} us |" for m in MODES]
    rows.append(f"| executor / pump, pump / wire (subscriber) | "
                f"{s_med['executor'] / s_med['pump']:.1f}, {s_med['pump'] / s_med['wire']:.2f} | "
                f"pump / wire {p_med['pump'] / p_med['wire']:.2f} |")
    return rows
