"""Sends three malformed and one good section command to the conversion node and
counts the angle commands it answers with. python tests/helpers/graph_bad_input.py OUT.json"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
import rclpy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from lpre_plant.graph import contract as itf
from lpre_plant.graph.node_support import VectorInput, publish_vector, vector_publisher


def raw(label: str, data: list[float]) -> Float64MultiArray:
    m = Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label=label, size=len(data), stride=len(data))]
    m.data = data
    return m


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("bad_input")
    answers = []
    VectorInput(node, itf.TOPIC_ANGLES_CMD, lambda t, v: answers.append(t))
    pub = vector_publisher(node, itf.TOPIC_SECTIONS_CMD)
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.5)
    label = itf.label_for(itf.SECTION_NAMES)
    pub.publish(raw(label, [1.5, 1.0, 1.0, 1.0, 1.0]))  # wrong size
    pub.publish(raw("t,a,b,c,d,e", [1.5, 1.0, 1.0, 1.0, 1.0, 1.0]))  # wrong labels
    pub.publish(raw(label, [1.5, 1.0, float("nan"), 1.0, 1.0, 1.0]))  # NaN
    publish_vector(pub, 1.5, np.ones(5), itf.TOPIC_SECTIONS_CMD)  # good: the first instant
    t0 = time.monotonic()
    while time.monotonic() - t0 < 3.0:
        rclpy.spin_once(node, timeout_sec=0.05)
    with open(sys.argv[1], "w") as f:
        json.dump({"answers": len(answers)}, f)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
