"""The Fast DDS profile the launcher gives the run's nodes (sil_graph.NODE_DISCOVERY_PROFILE)
is one Fast DDS reads: a participant made with it logs no XML error and is seen by
another on the domain (a profile Fast DDS cannot parse is ignored with an error line, and
the nodes would announce every 3 s again)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from lpre_controller.bench.sil_graph import FASTDDS_PROFILES_ENV, NODE_DISCOVERY_PROFILE

pytestmark = pytest.mark.ros

PEER = """
import sys, time
import rclpy
rclpy.init()
node = rclpy.create_node(sys.argv[1])
deadline = time.monotonic() + 20.0
while sys.argv[2] not in node.get_node_names() and time.monotonic() < deadline:
    time.sleep(0.05)
print("sees", sys.argv[2], sys.argv[2] in node.get_node_names(), flush=True)
time.sleep(1.0)  # stay while the other looks
node.destroy_node()
rclpy.shutdown()
"""


def test_a_node_with_the_profile_parses_it_and_is_discovered(ros_env, tmp_path):
    path = tmp_path / "nodes.xml"
    path.write_text(NODE_DISCOVERY_PROFILE)
    with_profile = dict(ros_env, **{FASTDDS_PROFILES_ENV: str(path)})
    without = {k: v for k, v in ros_env.items() if k != FASTDDS_PROFILES_ENV}

    procs = [subprocess.Popen([sys.executable, "-c", PEER, me, other], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for me, other, env in (("lpre_profiled", "lpre_default", with_profile),
                                    ("lpre_default", "lpre_profiled", without))]
    outs = [p.communicate(timeout=60)[0] for p in procs]

    assert "sees lpre_default True" in outs[0], outs[0]
    assert "sees lpre_profiled True" in outs[1], outs[1]
    assert "XMLPARSER" not in outs[0] and "Error" not in outs[0], outs[0]
