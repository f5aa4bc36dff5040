#!/usr/bin/env python3
"""Replay a recording: republish all or some topics, with /clock, at a rate.

    scripts/replay.py RUN.mcap [--topics /lpre/state /lpre/reference] [--clock]
                      [--rate R | --as-fast-as-possible] [--loop]
                      [--wait-for-subscribers N] [--wait-timeout-s S]
                      [--start-delay-s S] [--linger-s S] [--history-depth N]
                      [--params-file play.yaml] [--domain N] [--ros-args ...]

A thin wrapper of `lpre_plant.recording.player_node` (parameters ``input``, ``topics``,
``clock``, ``rate``, ``loop``, ``wait_for_subscribers``, ...): the options
here override the parameters file, anything from ``--ros-args`` on goes to
rclpy. ``--clock`` publishes /clock from the log times (simulation time)
instead of the recorded /clock. Discovery stays on this host unless
ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise; ``--domain`` sets ROS_DOMAIN_ID.
Exit status 0 when the replay ended, 1 on an error, 2 on bad usage (one line:
rates and durations finite and >= 0, --domain 0..232, --params-file a ROS 2
parameters file).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from lpre_plant.cli.arg_types import (
    ArgumentParser,
    nonnegative_float,
    nonnegative_int,
    ros_domain_id,
    ros_params_file,
)
from lpre_plant.recording.command_line import command_line, ros_invocation


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("input", nargs="?", help="the .mcap recording")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="topics to replay")
    parser.add_argument("--clock", action="store_true", help="publish /clock from the log times")
    pace = parser.add_mutually_exclusive_group()
    pace.add_argument(
        "--rate", type=nonnegative_float, help="simulation s per wall s (default 1; 0: no pacing)"
    )
    pace.add_argument(
        "--as-fast-as-possible", action="store_true", help="no pacing (same as --rate 0)"
    )
    parser.add_argument("--loop", action="store_true", help="start over at the end until stopped")
    parser.add_argument("--wait-for-subscribers", type=nonnegative_int, metavar="N")
    parser.add_argument("--wait-timeout-s", type=nonnegative_float, metavar="S")
    parser.add_argument("--start-delay-s", type=nonnegative_float, metavar="S")
    parser.add_argument("--linger-s", type=nonnegative_float, metavar="S")
    parser.add_argument("--history-depth", type=nonnegative_int, metavar="N",
                        help="publisher depth (0: the contract's)")
    parser.add_argument("--params-file", type=ros_params_file, metavar="YAML",
                        help="ROS 2 parameters file")
    parser.add_argument("--domain", type=ros_domain_id, metavar="N",
                        help="ROS_DOMAIN_ID to use (0..232)")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args, ros_args = command_line(argv, parse_args)
    rate = 0.0 if args.as_fast_as_possible else args.rate
    pairs = [
        ("input", args.input),
        ("topics", args.topics),
        ("clock", args.clock or None),
        ("rate", rate),
        ("loop", args.loop or None),
        ("wait_for_subscribers", args.wait_for_subscribers),
        ("wait_timeout_s", args.wait_timeout_s),
        ("start_delay_s", args.start_delay_s),
        ("linger_s", args.linger_s),
        ("history_depth", args.history_depth),
    ]
    overrides, ros_args = ros_invocation(pairs, args.params_file, ros_args)

    from lpre_plant.recording import (
        player_node as player,  # after the environment is set: rclpy reads it
    )

    return player.run(overrides, ros_args)


if __name__ == "__main__":
    sys.exit(main())
