#!/usr/bin/env python3
"""Rewrite a recording that was never closed (its recorder was killed) or is damaged into a
valid one.

    scripts/bag_recover.py BROKEN.mcap [FIXED.mcap] [--overwrite]

Every readable chunk of BROKEN.mcap (the recorder flushes one at least every
``flush_period_s``) is copied with its schemas, channel metadata, log times
and bytes into FIXED.mcap (default: BROKEN.recovered.mcap), which gets new
indexes, statistics and the rosbag2 metadata record, so rosbags, Foxglove and
ros2 bag read it. A damaged chunk is skipped and the copy goes on from the
next readable record. Prints how many messages were kept (and lost, when the
source says how many it had) and the time spans of the damaged stretches.
Exit status 0 on success, 1 on an error (nothing readable: then nothing is
written; target exists), 2 on bad usage.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from lpre_plant.cli import arg_types
from lpre_plant.errors import RecordingError
from lpre_plant.recording.recovery import describe_damage, recover


def main(argv: Sequence[str] | None = None) -> int:
    parser = arg_types.ArgumentParser(description=__doc__.splitlines()[0])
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
    if result.source_complete:
        state = "was complete"
    else:
        state = f"was {'cut' if result.cut else 'damaged'} ({result.source_problem})"
    lost = "" if result.lost_messages is None else f", lost {result.lost_messages}"
    print(
        f"bag_recover.py: {args.source} {state}; kept {summary.message_count} messages"
        f"{lost} on {len(summary.counts)} topics in {summary.path}"
    )
    for damage in result.damage:
        print(f"  damaged {describe_damage(damage)}")
    if result.orphans:
        print(f"  {result.orphans} messages dropped: their channel or schema was unreadable")
    for topic, count in summary.counts.items():
        print(f"  {topic}: {count}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
