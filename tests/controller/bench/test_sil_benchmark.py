"""The SIL benchmark's in-process pieces: reading the plant's and the controller's logs and
a process's CPU."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from lpre_controller.bench.sil_benchmark import (
    parse_controller_log,
    parse_plant_log,
    process_cpu_s,
)

PLANT_LOG = """\
[INFO] [1797565096.900566282] [lpre_plant]: ready: lockstep run, seed -1, 1.5 s to 3.0 s
[INFO] [1797565097.000000000] [lpre_controller]: done: not the plant's line
[INFO] [1797565099.208083922] [lpre_plant]: done: 1.500 s simulated in 2.305 s wall \
(real-time factor 0.65); 0 malformed angle message(s) dropped
[INFO] [1797565099.209563521] [lpre_plant]: time split: plant integration 0.269 s, \
publishing 0.839 s, waiting for the rest of the graph 1.194 s
some unstamped line
"""


def test_plant_log_gives_ready_time_wall_time_and_time_split():
    info = parse_plant_log(PLANT_LOG)

    assert info == pytest.approx({"ready_epoch": 1797565096.900566282, "wall_s": 2.305,
                                  "integration_s": 0.269, "publishing_s": 0.839,
                                  "waiting_s": 1.194})


def test_a_log_without_the_plant_lines_gives_nothing():
    assert parse_plant_log("[INFO] [1.0] [lpre_controller]: ready: controller\n") == {}


def test_process_cpu_is_read_while_the_process_lives_and_none_after():
    assert process_cpu_s(os.getpid()) > 0.0
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait(30)
    assert process_cpu_s(child.pid) is None


@pytest.mark.ros
def test_the_controllers_step_time_line_reads_back_as_written():
    from lpre_controller.controller_node import step_time_line

    wall = [0.4, 0.5, 0.6, 3.0]
    cpu = [0.3, 0.4, 0.5, 0.7]
    line = step_time_line(wall, cpu)
    assert line.startswith("[lpre_controller] closed-loop steps: 4, wall median 0.550 ")
    got = parse_controller_log(f"[lpre_controller] stopping after 9 steps\n{line}\n")
    assert got == pytest.approx({"node_step_wall_median_ms": 0.55,
                                 "node_step_wall_p99_ms": 2.928,
                                 "step_cpu_median_ms": 0.45, "step_cpu_p99_ms": 0.694}, abs=1e-3)
    # an open-loop run has no closed-loop step: a line, and nothing to read
    assert parse_controller_log(step_time_line([], [])) == {}
