#!/usr/bin/env python3
"""Record the bench's topics to one rosbag2-style MCAP file until Ctrl-C / SIGTERM.

    scripts/record.py -o runs/x/run.mcap [--topics /clock /lpre/state ...]
                      [--chunk-size BYTES] [--flush-period-s S] [--overwrite]
                      [--params-file rec.yaml] [--domain N] [--ros-args ...]

A thin wrapper of `lpre_plant.recording.recorder_node` (parameters ``output``, ``topics``,
``chunk_size``, ``flush_period_s``, ``history_depth``, ``overwrite``): the
options here override the parameters file, and anything from ``--ros-args``
on goes to rclpy unchanged. Discovery stays on this host unless
ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise; ``--domain`` sets ROS_DOMAIN_ID.
Exit status 0 when the file was finalised, 1 on an error, 2 on bad usage.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from lpre_plant.cli import arg_types
from lpre_plant.recording.command_line import command_line, ros_invocation


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    parser = arg_types.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="Topics: /clock and every /lpre/* vector topic by default, but "
               "/lpre/valve_angles_period (a copy of /lpre/valve_angles).",
    )
    parser.add_argument("-o", "--output", help="the .mcap file to write")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="topics to record")
    parser.add_argument("--chunk-size", type=arg_types.positive_int, metavar="BYTES",
                        help="MCAP chunk size")
    parser.add_argument(
        "--flush-period-s", type=float, metavar="S", help="wall time between flushes (0: none)"
    )
    parser.add_argument("--history-depth", type=arg_types.positive_int, metavar="N",
                        help="subscription depth")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing file")
    parser.add_argument("--params-file", metavar="YAML", help="ROS 2 parameters file")
    parser.add_argument("--domain", type=arg_types.int64, metavar="N", help="ROS_DOMAIN_ID to use")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args, ros_args = command_line(argv, parse_args)
    pairs = [
        ("output", args.output),
        ("topics", args.topics),
        ("chunk_size", args.chunk_size),
        ("flush_period_s", args.flush_period_s),
        ("history_depth", args.history_depth),
        ("overwrite", args.overwrite or None),
    ]
    overrides, ros_args = ros_invocation(pairs, args.params_file, ros_args)

    from lpre_plant.recording import (
        recorder_node as recorder,  # after the environment is set: rclpy reads it
    )

    return recorder.run(overrides, ros_args)


if __name__ == "__main__":
    sys.exit(main())
