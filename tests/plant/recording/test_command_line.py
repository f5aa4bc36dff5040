"""lpre_plant.recording.command_line: own options, ``--ros-args`` and the environment
of scripts/record.py and scripts/replay.py."""

from __future__ import annotations

import argparse
import os

import pytest

from lpre_plant.recording.command_line import command_line, ros_invocation, split_ros_args


@pytest.mark.parametrize(
    ("argv", "own", "ros"),
    [
        (["-o", "x.mcap"], ["-o", "x.mcap"], []),
        (["-o", "x", "--ros-args", "-p", "a:=1"], ["-o", "x"], ["--ros-args", "-p", "a:=1"]),
        (["--ros-args"], [], ["--ros-args"]),
    ],
    ids=["own-only", "both", "ros-only"],
)
def test_split_ros_args(argv, own, ros):
    assert split_ros_args(argv) == (own, ros)


def test_ros_invocation_keeps_given_options_and_puts_the_params_file_first():
    pairs = [("output", "x.mcap"), ("topics", None), ("overwrite", True)]

    assert ros_invocation(pairs, None, []) == ({"output": "x.mcap", "overwrite": True}, [])
    _, ros_args = ros_invocation(pairs, "rec.yaml", ["--ros-args", "-p", "a:=1"])
    assert ros_args == ["--ros-args", "--params-file", "rec.yaml", "-p", "a:=1"]
    assert ros_invocation([], "rec.yaml", [])[1] == ["--ros-args", "--params-file", "rec.yaml"]


def test_command_line_sets_the_domain_and_localhost_discovery(monkeypatch):
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE", raising=False)
    parser = argparse.ArgumentParser()
    parser.add_argument("--domain", type=int)

    args, ros_args = command_line(["--domain", "17", "--ros-args", "-p", "a:=1"], parser.parse_args)

    assert args.domain == 17 and ros_args == ["--ros-args", "-p", "a:=1"]
    assert os.environ["ROS_DOMAIN_ID"] == "17"
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
    command_line([], parser.parse_args)
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
