"""A hostile publisher on one topic of the graph: well-formed false messages (future
ticks, duplicates, the past, forged codes in the owner's name), and malformed ones
(wrong size, wrong labels, a label that is not UTF-8, NaN/Inf, 1e300 and 1e10 stamps),
until stopped.

python tests/helpers/graph_hostile.py TOPIC [--period-s 0.005]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import rclpy
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from lpre_plant.graph import authentication as auth
from lpre_plant.graph import contract as itf
from lpre_plant.model.run_config import RunConfig
from lpre_plant.model.valves import nominal_angles, section_max

CFG = RunConfig()
VALUES = {itf.TOPIC_STATE: np.full(12, 1.1), itf.TOPIC_STATE_SAMPLED: np.full(12, 1.1),
          itf.TOPIC_ANGLES: nominal_angles(),
          itf.TOPIC_ANGLES_PERIOD: np.tile(nominal_angles(), itf.DEFAULT_PERIOD_TICKS),
          itf.TOPIC_ANGLES_CMD: nominal_angles(), itf.TOPIC_SECTIONS_CMD: 0.5 * section_max(),
          itf.TOPIC_REFERENCE: np.concatenate([np.ones(12), 0.5 * section_max()]),
          # a feasible setpoint no throttle run publishes (MR_PI 5.3): were it taken, the
          # preprocessor's references would show it
          itf.TOPIC_SETPOINT: np.array([0.85, 5.3, 6.0, 1.0])}


def raw(label: str, data: list[float], size: int | None = None) -> Float64MultiArray:
    m = Float64MultiArray()
    n = len(data) if size is None else size
    m.layout.dim = [MultiArrayDimension(label=label, size=n, stride=n)]
    m.data = data
    return m


def not_utf8(msg: Float64MultiArray) -> bytes:
    """`msg` serialized with the bytes of its first value name made invalid UTF-8."""
    good = serialize_message(msg)
    name = msg.layout.dim[0].label.split(",")[1].encode()
    bad = good.replace(name, b"\xff\xfe" + name[2:], 1)
    assert bad != good
    return bad


def batch(topic: str, i: int) -> list[Float64MultiArray | bytes]:
    names = itf.VECTOR_TOPICS[topic].names
    v = VALUES[topic]
    label = itf.label_for(names)
    future = CFG.tick_time(min(CFG.n_ticks, 5 + i % 50))
    owner = itf.owners_of(topic)[0]
    forged = auth.sign(itf.pack(future, v, names), topic, owner, b"\x5a" * 32)
    return [
        itf.pack(future, v, names),  # a well-formed false message for a future tick
        itf.pack(CFG.t_start_s, v, names),  # the first tick again and again
        itf.pack(0.5, v, names),  # the past
        forged,  # a code in the owner's name, made with another key
        raw(label, [future, *v.tolist()[:-1]]),  # wrong size
        raw("t," + ",".join("x" for _ in names), [future, *v.tolist()]),  # wrong labels
        not_utf8(itf.pack(future, v, names)),  # a label that is not UTF-8 (serialized)
        raw(label, [future, math.nan, *v.tolist()[1:]]),  # NaN
        raw(label, [future, math.inf, *v.tolist()[1:]]),  # Inf
        raw(label, [1e300, *v.tolist()]),  # 1e300 stamp
        raw(label, [1e10, *v.tolist()]),  # 1e10 stamp
    ]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("topic")
    ap.add_argument("--period-s", type=float, default=0.005)
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("intruder")
    pub = node.create_publisher(Float64MultiArray, args.topic,
                                itf.qos_for(args.topic).to_rclpy())
    print("intruder ready", flush=True)
    i = 0
    try:
        while rclpy.ok():
            for msg in batch(args.topic, i):
                pub.publish(msg)
            i += 1
            time.sleep(args.period_s)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    main()
