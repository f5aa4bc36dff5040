#!/usr/bin/env python3
"""Rewrite a recording that was never closed (its recorder was killed) into a valid one.

    scripts/bag_recover.py BROKEN.mcap [FIXED.mcap] [--overwrite]

Every complete chunk of BROKEN.mcap (the recorder flushes one at least every
``flush_period_s``) is copied with its schemas, channel metadata, log times
and bytes into FIXED.mcap (default: BROKEN.recovered.mcap), which gets new
indexes, statistics and the rosbag2 metadata record, so rosbags, Foxglove and
ros2 bag read it. Prints what was recovered. Exit status 0 on success, 1 on
an error (e.g. not an MCAP file, target exists), 2 on bad usage.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from lpre_plant.errors import RecordingError
from lpre_plant.recording.recovery import recover


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", type=Path, help="the unfinished .mcap recording")
    parser.add_argument("target", type=Path, nargs="?", help="the .mcap file to write")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing target")
    args = parser.parse_args(argv)
    target = args.target or args.source.with_name(f"{args.source.stem}.recovered.mcap")
    try:
        result = recover(args.source, target, overwrite=args.overwrite)
    except RecordingError as err:
        print(f"bag_recover.py: {err}", file=sys.stderr)
        return 1
    summary = result.summary
    state = "was complete" if result.source_complete else f"was cut ({result.source_problem})"
    print(
        f"bag_recover.py: {args.source} {state}; wrote {summary.message_count} messages "
        f"on {len(summary.counts)} topics to {summary.path}"
    )
    for topic, count in summary.counts.items():
        print(f"  {topic}: {count}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
