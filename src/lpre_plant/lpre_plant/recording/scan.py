"""One sequential pass over an MCAP file, for the readers and recovery.

`McapScan` reads the records of a recording in file order, keeps its header,
schemas, channels, metadata and statistics, counts the messages per channel
and yields them with their channel. It also reads a file whose writer was
killed: the complete chunks before the cut, then it stops and says why
(``complete`` False, ``error``), raising RecordingError or issuing a
`TruncatedRecordingWarning` as its caller asks. This module imports no rclpy.
"""

from __future__ import annotations

import struct
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from mcap.exceptions import InvalidMagic, McapError
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader

from lpre_plant.errors import RecordingError

__all__ = ["McapScan", "TruncatedRecordingWarning"]


class TruncatedRecordingWarning(UserWarning):
    """A recording ends before its footer (its writer was killed); only the
    complete chunks before the cut were read."""


@dataclass
class McapScan:
    """One sequential pass over an MCAP file (works on a truncated file too)."""

    path: Path
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    statistics: Statistics | None = None
    counts: dict[int, int] = field(default_factory=dict)
    complete: bool = False
    error: str = ""

    def messages(
        self, allow_truncated: bool, warn: bool = True
    ) -> Iterator[tuple[Channel, Message]]:
        """The file's messages with their channels, in file order.

        A file cut short raises RecordingError after its last readable message
        unless ``allow_truncated``; allowed, it issues a `TruncatedRecordingWarning`
        if ``warn``.
        """
        try:
            stream = self.path.open("rb")
        except OSError as err:
            raise RecordingError(f"cannot open recording {str(self.path)!r}: {err}") from err
        with stream:
            yield from self._records(stream)
        if not self.complete:
            message = (
                f"{self.path} is truncated ({self.error}); it was not closed, e.g. its "
                f"recorder was killed. Read it with allow_truncated=True or rewrite it "
                f"with scripts/bag_recover.py"
            )
            if not allow_truncated:
                raise RecordingError(message)
            if warn:
                warnings.warn(message, TruncatedRecordingWarning, stacklevel=3)

    def _records(self, stream: IO[bytes]) -> Iterator[tuple[Channel, Message]]:
        records = StreamReader(stream, validate_crcs=True).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                self.complete = True
                return
            except InvalidMagic as err:
                if self.header is None:
                    raise RecordingError(f"{self.path} is not an MCAP file: {err}") from err
                self.error = f"bad magic at the end: {err}"
                return
            except (McapError, struct.error, ValueError, EOFError) as err:
                if self.header is None:
                    raise RecordingError(f"{self.path} has no readable MCAP header: {err}") from err
                self.error = str(err) or type(err).__name__
                return
            if isinstance(record, Message):
                channel = self.channels.get(record.channel_id)
                if channel is None:
                    raise RecordingError(
                        f"{self.path}: message on channel {record.channel_id} before its channel"
                    )
                self.counts[record.channel_id] = self.counts.get(record.channel_id, 0) + 1
                yield channel, record
            elif isinstance(record, Header):
                self.header = record
            elif isinstance(record, Schema):
                self.schemas[record.id] = record
            elif isinstance(record, Channel):
                self.channels[record.id] = record
            elif isinstance(record, Metadata):
                self.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Statistics):
                self.statistics = record
            elif isinstance(record, Footer):
                self.complete = True

    def msgtype(self, channel: Channel) -> str:
        """The message type of ``channel`` (its schema's name; "" without a schema)."""
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ""
