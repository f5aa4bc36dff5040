"""Test peer that plays the neighbours of one node and records its answers.

python tests/helpers/graph_drive.py actuator OUT.json  - plays the plant (ticks) and the
    conversion (a step angle command at t_start), records /lpre/valve_angles (list
    "ticks") and /lpre/valve_angles_period (list "periods")
python tests/helpers/graph_drive.py conversion OUT.json - sends section commands,
    records the angle commands
python tests/helpers/graph_drive.py plant OUT.json OPEN - plays the actuator and the
    controller's sequence commands (every one given) on each control instant's
    /lpre/state_sampled: holds the start angles, or opens VGH by OPEN rad at once;
    records /lpre/outputs (the angles a period at a time, as the actuator sends them)
Each drives a node started with t_start_s 1.5 (CFG, the continuous window).
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
import rclpy
from rosgraph_msgs.msg import Clock

from lpre_plant.graph import contract as itf
from lpre_plant.graph.node_support import VectorInput, publish_vector, vector_publisher
from lpre_plant.model.run_config import RunConfig, servo_at_start
from lpre_plant.model.valves import VALVE_SPECS

CFG = RunConfig()
ALPHA_MAX = np.array([s.alpha_max_rad for s in VALVE_SPECS])


def wait_subscribers(node, pub, n=1, timeout=20.0) -> None:
    deadline = time.monotonic() + timeout
    while pub.get_subscription_count() < n and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.3)


def spin_until(node, cond, timeout=10.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.01)


def drive_actuator(node, out: list, periods: list) -> None:
    VectorInput(node, itf.TOPIC_ANGLES, lambda t, v: out.append([t, *v.tolist()]))
    VectorInput(node, itf.TOPIC_ANGLES_PERIOD, lambda t, v: periods.append([t, *v.tolist()]))
    pub_state = vector_publisher(node, itf.TOPIC_STATE)
    pub_cmd = vector_publisher(node, itf.TOPIC_ANGLES_CMD)
    wait_subscribers(node, pub_state)
    wait_subscribers(node, pub_cmd)
    _, cmd0 = servo_at_start(CFG)
    # small steps and big ones, within the valve travel (the actuator drops commands beyond)
    step = np.minimum(cmd0 + np.array([0.02, 0.02, 0.6, 0.6, 0.02]), ALPHA_MAX)
    for k in range(400):
        t = CFG.tick_time(k)
        if CFG.is_control_tick(k):
            publish_vector(pub_cmd, t, step, itf.TOPIC_ANGLES_CMD)
        publish_vector(pub_state, t, np.ones(12), itf.TOPIC_STATE)
        spin_until(node, lambda k=k: len(out) > k)


def drive_conversion(node, out: list) -> None:
    VectorInput(node, itf.TOPIC_ANGLES_CMD, lambda t, v: out.append([t, *v.tolist()]))
    pub = vector_publisher(node, itf.TOPIC_SECTIONS_CMD)
    wait_subscribers(node, pub)
    rng = np.random.default_rng(0)
    from lpre_plant.model.valves import section_max

    for k in range(50):
        u = rng.uniform(0.05, 0.95, 5) * section_max()
        out.append(["sent", 1.5 + 0.01 * k, *u.tolist()])
        publish_vector(pub, 1.5 + 0.01 * k, u, itf.TOPIC_SECTIONS_CMD)
        spin_until(node, lambda k=k: len(out) >= 2 * (k + 1))


def drive_plant(node, out: list, open_rad: float) -> None:
    VectorInput(node, itf.TOPIC_OUTPUTS, lambda t, v: out.append([t, *v.tolist()]))
    # the control instants drive a lockstep period, as the controller and the actuator do:
    # the plant publishes the period's other states only after the next instant
    state = VectorInput(node, itf.TOPIC_STATE_SAMPLED)
    pub = vector_publisher(node, itf.TOPIC_ANGLES_PERIOD)
    pub_events = vector_publisher(node, itf.TOPIC_SEQUENCE_EVENTS)
    servo, _ = servo_at_start(CFG)
    alpha = servo.alpha + np.array([0.0, 0.0, open_rad, 0.0, 0.0])
    done = {"k": -1}
    node.create_subscription(Clock, itf.TOPIC_CLOCK, lambda m: None, 10)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not out or out[-1][0] < 1.8 - 1e-9):
        rclpy.spin_once(node, timeout_sec=0.01)
        if state.t is not None:
            k = CFG.tick_index(state.t)
            if k > done["k"] and k < CFG.n_ticks:
                publish_vector(pub_events, state.t, np.ones(3), itf.TOPIC_SEQUENCE_EVENTS)
                publish_vector(pub, state.t, np.tile(alpha, CFG.ticks_per_control),
                               itf.TOPIC_ANGLES_PERIOD)
                done["k"] = k


def main() -> None:
    role, path = sys.argv[1], sys.argv[2]
    rclpy.init()
    node = rclpy.create_node(f"drive_{role}")
    out: list = []
    if role == "actuator":
        periods: list = []
        drive_actuator(node, out, periods)
        out = {"ticks": out, "periods": periods}  # type: ignore[assignment]
    elif role == "conversion":
        drive_conversion(node, out)
    else:
        drive_plant(node, out, float(sys.argv[3]))
    with open(path, "w") as f:
        json.dump(out, f)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
