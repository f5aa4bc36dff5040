"""The MCAP writer of a recording: `BagWriter` writes serialized (CDR) messages into one
rosbag2-style ``.mcap`` file (the layout of `lpre_plant.recording.layout`).

Chunks are uncompressed and small, with their message indexes; closing the
writer adds a Statistics record, the summary and a ``rosbag2`` Metadata record
whose ``serialized_metadata`` is the bag's metadata YAML, so ``ros2 bag
info``, Foxglove and rosbags read the file. This module imports no rclpy.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from lpre_plant import __version__
from lpre_plant.errors import RecordingError
from lpre_plant.recording.layout import (
    DEFAULT_CHUNK_SIZE,
    MAX_LOG_TIME_NS,
    MESSAGE_ENCODING,
    METADATA_KEY,
    METADATA_NAME,
    PROFILE,
    ROSBAG2_VERSION,
    SCHEMA_ENCODING,
    dump_yaml,
)
from lpre_plant.recording.qos import OfferedQos
from lpre_plant.recording.schemas import message_definition, type_hash

__all__ = ["BagSummary", "BagWriter"]


@dataclass
class _TopicEntry:
    name: str
    msgtype: str
    channel_id: int
    offered_qos: list[dict[str, Any]]
    type_hash: str
    count: int = 0


@dataclass(frozen=True)
class BagSummary:
    """What a closed `BagWriter` wrote."""

    path: Path
    message_count: int
    counts: Mapping[str, int]
    start_ns: int
    end_ns: int


class BagWriter:
    """Writes one rosbag2-style MCAP file from serialized (CDR) messages.

    ``add_topic`` before the first ``write`` of a topic; ``close`` (or leaving
    the ``with`` block, also on an exception) writes the ``rosbag2`` metadata
    record and the summary. ``flush`` ends the current chunk and pushes it to
    the file, so a writer that is killed leaves every flushed chunk readable
    (see `lpre_plant.recording.recovery`). The file is refused if it exists,
    unless ``overwrite``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        overwrite: bool = False,
        library: str | None = None,
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        self.path = Path(path)
        if self.path.suffix != ".mcap":
            raise RecordingError(f"recording path must end in .mcap, got {str(self.path)!r}")
        if not isinstance(chunk_size, int) or chunk_size < 1:
            raise RecordingError(
                f"chunk size must be a positive number of bytes, got {chunk_size!r}"
            )
        if self.path.is_dir():
            raise RecordingError(f"recording path {str(self.path)!r} is a directory")
        if self.path.exists() and not overwrite:
            raise RecordingError(f"recording {str(self.path)!r} exists; refusing to overwrite it")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[bytes] | None = self.path.open("wb")
        except OSError as err:
            raise RecordingError(f"cannot create recording {str(self.path)!r}: {err}") from err
        #: The bag metadata's ``custom_data`` (string to string), written at close.
        self.custom_data: dict[str, str] = dict(custom_data or {})
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.NONE)
        self._writer.start(profile=PROFILE, library=library or f"lpre_plant {__version__}")
        self._file.flush()  # the header is on disk even if the writer dies now
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _TopicEntry] = {}
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        self.summary: BagSummary | None = None

    @property
    def closed(self) -> bool:
        return self._file is None

    def has_topic(self, topic: str) -> bool:
        return topic in self._topics

    def add_topic(
        self,
        topic: str,
        msgtype: str,
        offered_qos: Sequence[OfferedQos] = (),
        topic_type_hash: str | None = None,
    ) -> None:
        """Register ``topic`` (a schema for a type not seen yet, then a channel).

        ``offered_qos`` are the publishers' profiles; ``topic_type_hash`` defaults
        to the installed type's hash.
        """
        definition = message_definition(msgtype)
        self.add_channel(
            topic,
            msgtype,
            SCHEMA_ENCODING,
            definition.encode("utf-8"),
            offered_qos=[qos.to_dict() for qos in offered_qos],
            topic_type_hash=topic_type_hash or type_hash(msgtype),
        )

    def add_channel(
        self,
        topic: str,
        msgtype: str,
        schema_encoding: str,
        schema_data: bytes,
        *,
        offered_qos: list[dict[str, Any]],
        topic_type_hash: str,
    ) -> None:
        """Register a topic from its schema as given (used to copy a recording)."""
        self._check_open()
        if topic in self._topics:
            raise RecordingError(f"topic {topic} is already in {self.path.name}")
        if msgtype not in self._schemas:
            self._schemas[msgtype] = self._writer.register_schema(
                name=msgtype, encoding=schema_encoding, data=schema_data
            )
        metadata = {
            "offered_qos_profiles": dump_yaml(offered_qos) if offered_qos else "",
            "topic_type_hash": topic_type_hash,
        }
        channel_id = self._writer.register_channel(
            topic=topic,
            message_encoding=MESSAGE_ENCODING,
            schema_id=self._schemas[msgtype],
            metadata=metadata,
        )
        self._topics[topic] = _TopicEntry(topic, msgtype, channel_id, offered_qos, topic_type_hash)

    def write(
        self,
        topic: str,
        log_time_ns: int,
        data: bytes,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one serialized message; the publish time defaults to the log time."""
        self._check_open()
        entry = self._topics.get(topic)
        if entry is None:
            raise RecordingError(f"write on {topic} before add_topic")
        if not 0 <= log_time_ns <= MAX_LOG_TIME_NS:
            raise RecordingError(f"log time {log_time_ns} ns on {topic} is not a uint64")
        entry.count += 1
        self._writer.add_message(
            channel_id=entry.channel_id,
            log_time=log_time_ns,
            data=bytes(data),
            publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
            sequence=entry.count % 2**32,
        )
        if self._start_ns is None or log_time_ns < self._start_ns:
            self._start_ns = log_time_ns
        if self._end_ns is None or log_time_ns > self._end_ns:
            self._end_ns = log_time_ns

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Append an MCAP metadata record ``name`` (string to string); ``rosbag2`` is the
        writer's own, written at close."""
        self._check_open()
        if name == METADATA_NAME:
            raise RecordingError(f"the metadata record {METADATA_NAME!r} is written at close")
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def flush(self) -> None:
        """End the current chunk and push everything written so far to the file."""
        self._check_open()
        self._writer.flush()

    def close(self) -> BagSummary:
        """Write the rosbag2 metadata record and the summary; close the file.

        Closing again returns the same summary.
        """
        if self._file is None:
            if self.summary is None:
                raise RecordingError(f"{self.path.name}: an earlier close failed")
            return self.summary
        try:
            self._writer.flush()
            self._writer.add_metadata(
                METADATA_NAME, {METADATA_KEY: dump_yaml(self._rosbag2_metadata())}
            )
            self._writer.finish()
        finally:
            self._file.close()
            self._file = None
        counts = MappingProxyType({t.name: t.count for t in self._topics.values()})
        self.summary = BagSummary(
            path=self.path,
            message_count=sum(counts.values()),
            counts=counts,
            start_ns=self._start_ns or 0,
            end_ns=self._end_ns or 0,
        )
        return self.summary

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._file is None:
            raise RecordingError(f"recording {self.path.name} is closed")

    def _rosbag2_metadata(self) -> dict[str, Any]:
        start = self._start_ns or 0
        duration = (self._end_ns or 0) - start
        count = sum(t.count for t in self._topics.values())
        return {
            "version": ROSBAG2_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.msgtype,
                        "serialization_format": MESSAGE_ENCODING,
                        "offered_qos_profiles": t.offered_qos,
                        "type_description_hash": t.type_hash,
                    },
                    "message_count": t.count,
                }
                for t in self._topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.path.name],
            "files": [
                {
                    "path": self.path.name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": self.custom_data or None,
            "ros_distro": "jazzy",
        }
