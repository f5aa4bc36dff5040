"""Test peer of the SIL graph: publishes a reference (latched), records what the
graph says, and writes it as JSON when the plant's clock stops.

python tests/helpers/graph_probe.py OUT.json [--reference 17 numbers] [--seconds N]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor

from lpre_plant.graph import contract as itf
from lpre_plant.graph.input_pump import spin_until_quiet
from lpre_plant.graph.node_support import (
    ClockWatchdog,
    VectorInput,
    publish_vector,
    vector_publisher,
)

TOPICS = (itf.TOPIC_STATE, itf.TOPIC_SECTIONS_CMD, itf.TOPIC_ANGLES, itf.TOPIC_ANGLES_CMD,
          itf.TOPIC_CONTROLLER_STATUS, itf.TOPIC_OUTPUTS, itf.TOPIC_SEQUENCE_EVENTS,
          itf.TOPIC_STATE_TRUE)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--reference", type=float, nargs=17, default=None)
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--stop-after-commands", type=int, default=0,
                    help="stop once this many section commands came in")
    ap.add_argument("--name", default="graph_probe",
                    help="node name (lpre_preproc: its reference is the owner's in a keyed graph)")
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node(args.name)
    got: dict[str, list] = {t: [] for t in TOPICS}
    for topic in TOPICS:
        VectorInput(node, topic, lambda t, v, topic=topic: got[topic].append([t, *v.tolist()]))
    if args.reference is not None:
        pub = vector_publisher(node, itf.TOPIC_REFERENCE)
        publish_vector(pub, 0.0, np.array(args.reference), itf.TOPIC_REFERENCE)
    dog = ClockWatchdog(node, 0.5)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    print("probe ready", flush=True)
    t0 = time.monotonic()
    want = args.stop_after_commands
    while time.monotonic() - t0 < args.seconds and not dog.stalled():
        ex.spin_once(timeout_sec=0.05)
        if want and len(got[itf.TOPIC_SECTIONS_CMD]) >= want:
            break
    # take what is still queued (a loaded machine may lag the graph): until quiet
    spin_until_quiet(lambda: ex.spin_once(timeout_sec=0.05),
                     lambda: sum(len(v) for v in got.values()), quiet_s=0.3, max_s=math.inf)
    with open(args.out, "w") as f:
        json.dump(got, f)
    print("probe done", flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
