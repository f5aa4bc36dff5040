"""The command-line plumbing of scripts/record.py and scripts/replay.py.

Both scripts take their own options, then ``--ros-args ...`` for rclpy
unchanged; their options become parameter overrides of the node, a
``--params-file`` goes to rclpy, ``--domain`` sets ROS_DOMAIN_ID, and
discovery stays on this host unless ROS_AUTOMATIC_DISCOVERY_RANGE says
otherwise. This module imports no rclpy: the environment is set before the
node module (and so rclpy) is imported.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence

__all__ = ["command_line", "ros_invocation", "split_ros_args"]


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(own arguments, ``--ros-args ...`` and what follows)."""
    argv = list(argv)
    if "--ros-args" in argv:
        at = argv.index("--ros-args")
        return argv[:at], argv[at:]
    return argv, []


def ros_invocation(
    pairs: Sequence[tuple[str, object]], params_file: str | None, ros_args: list[str]
) -> tuple[dict[str, object], list[str]]:
    """(parameter overrides from the options given, rclpy arguments with the params file)."""
    overrides = {name: value for name, value in pairs if value is not None}
    if params_file:
        ros_args = ["--ros-args", "--params-file", params_file, *ros_args[1:]]
    return overrides, ros_args


def command_line(
    argv: Sequence[str] | None, parse: Callable[[Sequence[str]], argparse.Namespace]
) -> tuple[argparse.Namespace, list[str]]:
    """Parse the own options with ``parse``, keep ``--ros-args ...`` for rclpy, and set
    the environment rclpy reads: ``--domain``, localhost-only discovery by default."""
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = parse(own)
    if args.domain is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return args, ros_args
