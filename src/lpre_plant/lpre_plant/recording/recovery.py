"""Recovery of a recording whose writer was killed: `recover` rewrites the readable
part of such a file into a complete one.

The copy keeps the schemas, the channel metadata, the log and publish times
and the message bytes of every complete chunk before the cut, and gets new
indexes, statistics and a ``rosbag2`` metadata record whose ``custom_data``
keeps the source's and names it (``recovered_from``). scripts/bag_recover.py
is its command line. This module imports no rclpy.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.records import Channel

from lpre_plant.errors import RecordingError
from lpre_plant.recording.layout import METADATA_KEY, METADATA_NAME
from lpre_plant.recording.qos import parse_offered_qos
from lpre_plant.recording.scan import McapScan
from lpre_plant.recording.writer import BagSummary, BagWriter

__all__ = ["RecoveryResult", "recover"]


@dataclass(frozen=True)
class RecoveryResult:
    """What `recover` wrote: the new file's summary and what the source lacked."""

    summary: BagSummary
    source_complete: bool
    source_problem: str


def recover(
    source: str | os.PathLike[str],
    target: str | os.PathLike[str],
    *,
    overwrite: bool = False,
) -> RecoveryResult:
    """Rewrite the readable part of ``source`` (e.g. a killed recorder's file) as a
    complete recording ``target``: same schemas, channel metadata, times and
    bytes, new indexes, statistics and rosbag2 metadata record.
    """
    source_path, target_path = Path(source), Path(target)
    if source_path.resolve() == target_path.resolve():
        raise RecordingError("recover writes a new file; give a target other than the source")
    scan = McapScan(source_path)
    with BagWriter(target_path, overwrite=overwrite) as writer:
        for channel, message in scan.messages(allow_truncated=True, warn=False):
            if not writer.has_topic(channel.topic):
                _copy_channel(scan, channel, writer)
            writer.write(channel.topic, message.log_time, message.data, message.publish_time)
        for channel in scan.channels.values():  # topics without messages
            if not writer.has_topic(channel.topic):
                _copy_channel(scan, channel, writer)
        old = scan.metadata.get(METADATA_NAME, {}).get(METADATA_KEY)
        if old:
            writer.custom_data.update((yaml.safe_load(old) or {}).get("custom_data") or {})
        writer.custom_data["recovered_from"] = source_path.name
    summary = writer.close()
    return RecoveryResult(summary, scan.complete, scan.error)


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
