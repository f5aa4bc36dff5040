"""Bad parameters of the nodes: one line on stderr and exit 2 (node_support.run_node)."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

CASES = [
    ("lpre_controller.controller_node", ["-p", "mpc.bogus:=1"], "unknown parameter"),
    ("lpre_controller.controller_node", ["-p", "mpc.dt_s:=0.02"], "must equal"),
    ("lpre_controller.controller_node", ["-p", "clock_timeout_s:=-1.0"], "positive"),
    ("lpre_controller.controller_node", ["-p", "controller:=nope"], "unknown controller"),
    ("lpre_plant.conversion_node", ["-p", "bogus:=1"], "unknown parameter"),
    ("lpre_plant.actuator_node", ["-p", "mode:=bogus"], "mode"),
    # the hand-over: before the sequence's last command (the chamber igniter, 0.45 s),
    # after the run's end, off the 10 ms grid, NaN; a window starting after it
    ("lpre_controller.controller_node", ["-p", "handover_s:=0.3"],
     "not after the start sequence's last command (chamber igniter at 0.45 s)"),
    ("lpre_plant.plant_node", ["-p", "handover_s:=3.5"], "must be before the run's end"),
    ("lpre_plant.actuator_node", ["-p", "handover_s:=1.2345"], "not on the control grid"),
    ("lpre_plant.plant_node", ["-p", "handover_s:=.nan"], "handover_s must be a finite"),
    ("lpre_plant.conversion_node", ["-p", "t_start_s:=2.0"], "after handover_s = 1.5 s"),
]


@pytest.mark.parametrize(("module", "args", "words"), CASES)
def test_a_bad_parameter_is_one_line_and_exit_2(ros_env, module, args, words):
    proc = subprocess.run([sys.executable, "-m", module, "--ros-args", *args], env=ros_env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = [s for s in proc.stderr.splitlines() if s.strip()]
    assert len(lines) == 1 and "bad parameter" in lines[0] and words in lines[0], proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr


def test_a_params_file_for_no_node_is_refused(ros_env, tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("lpre_controllr:\n  ros__parameters:\n    controller: pid\n")
    proc = subprocess.run([sys.executable, "-m", "lpre_controller.controller_node",
                           "--ros-args", "--params-file", str(path)], env=ros_env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "has no section for node lpre_controller" in proc.stderr


def test_a_foreign_publisher_is_named(ros_processes, ros_env):
    import os
    import time

    import rclpy

    from lpre_plant.graph.publishers import foreign_publishers
    from rosproc import HELPERS

    ros_processes([HELPERS / "graph_hostile.py", "/lpre/valve_angles", "--period-s", "0.2"],
                  ros_env).wait_for_line(lambda s: "intruder ready" in s, 30)
    old = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = ros_env["ROS_DOMAIN_ID"]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("lpre_launcher_probe", context=ctx)
        found = []
        deadline = time.monotonic() + 10
        while not found and time.monotonic() < deadline:
            time.sleep(0.2)
            found = foreign_publishers(node)
        assert [f.describe() for f in found] == ["/intruder publishes /lpre/valve_angles"]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        if old is None:
            os.environ.pop("ROS_DOMAIN_ID")
        else:
            os.environ["ROS_DOMAIN_ID"] = old
