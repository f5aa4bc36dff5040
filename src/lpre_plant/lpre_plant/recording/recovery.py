"""Recovery of a recording whose writer was killed or whose bytes were damaged:
`recover` rewrites the readable part of such a file into a complete one.

The copy keeps the schemas, the channel metadata, the log and publish times
and the message bytes of every readable chunk: a damaged chunk is skipped and
the copy goes on from the next record that parses (`lpre_plant.recording.scan`),
so one bad byte loses one chunk, not the rest of the file. It gets new indexes,
statistics and a ``rosbag2`` metadata record whose ``custom_data`` keeps the
source's and names it (``recovered_from``). `RecoveryResult` says how many
messages were kept, how many the source's statistics say were lost, and the
time spans of the damaged stretches. When nothing is readable nothing is
written. scripts/bag_recover.py is its command line. This module imports no
rclpy.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.records import Channel, Message

from lpre_plant.errors import RecordingError
from lpre_plant.recording.layout import METADATA_KEY, METADATA_NAME, NS_PER_S
from lpre_plant.recording.qos import parse_offered_qos
from lpre_plant.recording.scan import Damage, McapScan
from lpre_plant.recording.writer import BagSummary, BagWriter

__all__ = ["RecoveryResult", "describe_damage", "recover"]


@dataclass(frozen=True)
class RecoveryResult:
    """What `recover` wrote: the new file's summary and what the source lacked.

    ``lost_messages`` is the source's own count (its statistics record) less
    the messages kept, None when the source has no readable statistics;
    ``damage`` lists the unreadable stretches with the log times around them;
    ``orphans`` counts messages dropped because their channel or schema was lost.
    """

    summary: BagSummary
    source_complete: bool
    source_problem: str
    damage: tuple[Damage, ...] = ()
    lost_messages: int | None = None
    orphans: int = 0
    #: The source only lacks its end (one unreadable stretch, up to the end of the file).
    cut: bool = False


def describe_damage(damage: Damage) -> str:
    """``bytes 2000-66000 (reason): messages lost between 1.510 s and 2.130 s``."""

    def when(ns: int | None, missing: str) -> str:
        return missing if ns is None else f"{ns / NS_PER_S:.3f} s"

    span = (f"messages lost between {when(damage.before_ns, 'the start')} and "
            f"{when(damage.after_ns, 'the end')}")
    return f"bytes {damage.start}-{damage.end} ({damage.reason}): {span}"


def recover(
    source: str | os.PathLike[str],
    target: str | os.PathLike[str],
    *,
    overwrite: bool = False,
) -> RecoveryResult:
    """Rewrite the readable part of ``source`` (e.g. a killed recorder's file) as a
    complete recording ``target``: same schemas, channel metadata, times and
    bytes, new indexes, statistics and rosbag2 metadata record.

    RecordingError, and no ``target`` written, when nothing in ``source`` is
    readable (not an MCAP file, an empty file, no channel).
    """
    source_path, target_path = Path(source), Path(target)
    if source_path.resolve() == target_path.resolve():
        raise RecordingError("recover writes a new file; give a target other than the source")
    if target_path.exists() and not overwrite:  # before reading: nothing is touched
        raise RecordingError(f"recording {str(target_path)!r} exists; refusing to overwrite it")
    scan = McapScan(source_path)
    messages: list[tuple[Channel, Message]] = list(
        scan.messages(allow_truncated=True, warn=False)
    )
    usable = {i: c for i, c in scan.channels.items() if c.schema_id in scan.schemas}
    if not usable:
        raise RecordingError(
            f"nothing readable in {source_path} ({scan.error or 'no channel'}); wrote nothing"
        )
    orphans = scan.orphans + sum(1 for c, _ in messages if c.id not in usable)
    with BagWriter(target_path, overwrite=overwrite) as writer:
        for channel, message in messages:
            if channel.id not in usable:  # its schema was lost: the bytes cannot be described
                continue
            if not writer.has_topic(channel.topic):
                _copy_channel(scan, channel, writer)
            writer.write(channel.topic, message.log_time, message.data, message.publish_time)
        for channel in usable.values():  # topics without messages
            if not writer.has_topic(channel.topic):
                _copy_channel(scan, channel, writer)
        writer.custom_data.update(_old_custom_data(scan))
        writer.custom_data["recovered_from"] = source_path.name
    summary = writer.close()
    lost = None
    if scan.statistics is not None:
        lost = max(0, scan.statistics.message_count - summary.message_count)
    cut = len(scan.damage) == 1 and scan.damage[0].end >= scan.size
    return RecoveryResult(summary, scan.complete, scan.error, tuple(scan.damage), lost, orphans,
                          cut)


def _old_custom_data(scan: McapScan) -> dict[str, str]:
    old = scan.metadata.get(METADATA_NAME, {}).get(METADATA_KEY)
    if not old:
        return {}
    try:
        custom = (yaml.safe_load(old) or {}).get("custom_data") or {}
    except (yaml.YAMLError, AttributeError):
        return {}
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}


def _copy_channel(scan: McapScan, channel: Channel, writer: BagWriter) -> None:
    schema = scan.schemas.get(channel.schema_id)
    if schema is None:
        raise RecordingError(f"{scan.path}: no schema for {channel.topic}")
    qos = parse_offered_qos(channel.metadata.get("offered_qos_profiles", ""))
    writer.add_channel(
        channel.topic,
        schema.name,
        schema.encoding,
        schema.data,
        offered_qos=[q.to_dict() for q in qos],
        topic_type_hash=channel.metadata.get("topic_type_hash", ""),
    )
