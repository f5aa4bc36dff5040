"""One sequential pass over an MCAP file, for the readers and recovery.

`McapScan` reads the records of a recording in file order, keeps its header,
schemas, channels, metadata and statistics, counts the messages per channel
and yields them with their channel. Every length read from the file is checked
against the file's size before anything is read or allocated, so a flipped
byte in a record length is a damaged record, never a MemoryError.

A file that is cut (its writer was killed) or damaged is read up to the first
unreadable record; then the scan stops and says why (``complete`` False,
``error``), raising RecordingError or issuing a `TruncatedRecordingWarning` as
its caller asks. A caller that allows it (``allow_truncated``) also gets what
lies beyond a damaged record: the scan looks forward for the next record that
parses (a chunk only when its CRC checks), goes on from there and notes each
unreadable stretch in ``damage`` with the log times around it. Messages whose
channel comes later in the file (its chunk was damaged; the summary repeats
it) are yielded at the end. This module imports no rclpy.
"""

from __future__ import annotations

import re
import struct
import warnings
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
    Statistics,
)
from mcap.stream_reader import breakup_chunk

from lpre_plant.errors import RecordingError

__all__ = ["Damage", "McapScan", "TruncatedRecordingWarning"]

_MAGIC = b"\x89MCAP0\r\n"
_PREFIX = 9  # opcode (1) + record length (8)
_CHUNK_FIXED = 8 + 8 + 8 + 4 + 4 + 8  # times, sizes, crc, compression length, records length
#: A compressed chunk may not claim to expand by more than this factor.
_MAX_EXPANSION = 256
_RECORD_CLASSES = {
    Opcode.HEADER: Header.read,
    Opcode.SCHEMA: Schema.read,
    Opcode.CHANNEL: Channel.read,
    Opcode.METADATA: Metadata.read,
    Opcode.DATA_END: DataEnd.read,
    Opcode.FOOTER: Footer.read,
    Opcode.STATISTICS: Statistics.read,
}
_KNOWN = frozenset(int(op) for op in Opcode)
# Looking forward after damage: a message outside a chunk is too weak a sign of a record.
_RESYNC = re.compile(b"[" + re.escape(bytes(sorted(_KNOWN - {int(Opcode.MESSAGE)}))) + b"]")
_PARSE_ERRORS = (McapError, struct.error, ValueError, EOFError, UnicodeDecodeError,
                 OverflowError)


class TruncatedRecordingWarning(UserWarning):
    """A recording ends before its footer (its writer was killed) or is damaged; only
    its readable records were read."""


class _Unreadable(Exception):
    """The record at an offset does not parse (the reason is the message)."""


@dataclass
class Damage:
    """Unreadable bytes ``[start, end)`` of a file and the log times around them [ns].

    ``before_ns`` is the log time of the last message read before the damage,
    ``after_ns`` of the first one read after it (None where there is none).
    """

    start: int
    end: int
    reason: str
    before_ns: int | None = None
    after_ns: int | None = None


@dataclass
class McapScan:
    """One sequential pass over an MCAP file (works on a cut or damaged file too)."""

    path: Path
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    statistics: Statistics | None = None
    counts: dict[int, int] = field(default_factory=dict)
    complete: bool = False
    error: str = ""
    damage: list[Damage] = field(default_factory=list)
    #: Messages whose channel never appeared in the readable part (lost).
    orphans: int = 0
    size: int = 0

    def messages(
        self, allow_truncated: bool, warn: bool = True
    ) -> Iterator[tuple[Channel, Message]]:
        """The file's messages with their channels, in file order.

        A file cut short or damaged raises RecordingError after its last
        message before the first unreadable record unless ``allow_truncated``;
        allowed, the scan goes on past damaged records and issues a
        `TruncatedRecordingWarning` if ``warn``.
        """
        try:
            data = self.path.read_bytes()
        except OSError as err:
            raise RecordingError(f"cannot open recording {str(self.path)!r}: {err}") from err
        self.size = len(data)
        yield from self._scan(data, allow_truncated)
        if not self.complete:
            message = self.problem()
            if not allow_truncated:
                raise RecordingError(message)
            if warn:
                warnings.warn(message, TruncatedRecordingWarning, stacklevel=3)

    def problem(self) -> str:
        """What is wrong with the file, in one sentence ("" for a complete file)."""
        if self.complete:
            return ""
        cut = not self.damage or self.damage[-1].end >= self.size
        what = "is truncated" if cut and len(self.damage) <= 1 else "is damaged"
        return (
            f"{self.path} {what} ({self.error}); e.g. its recorder was killed or the file "
            f"was changed. Read it with allow_truncated=True (report.py --allow-truncated) "
            f"or rewrite it with scripts/bag_recover.py"
        )

    def msgtype(self, channel: Channel) -> str:
        """The message type of ``channel`` (its schema's name; "" without a schema)."""
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ""

    # --- the pass -------------------------------------------------------------------

    def _scan(self, data: bytes, lenient: bool) -> Iterator[tuple[Channel, Message]]:
        pending: list[Message] = []
        last_ns: list[int | None] = [None]
        pos: int | None = len(_MAGIC)
        if data[: len(_MAGIC)] != _MAGIC:
            if not lenient:
                raise RecordingError(f"{self.path} is not an MCAP file (no MCAP magic)")
            pos = self._resync(data, 0, "no MCAP magic at the start", last_ns[0])
        while pos is not None:
            if pos >= len(data):
                self._note(f"ends at byte {len(data)} before its footer")
                break
            try:
                records, end = _parse_at(data, pos, exact=False)
            except _Unreadable as err:
                if self.header is None and not self.channels and not lenient:
                    raise RecordingError(
                        f"{self.path} has no readable MCAP header: {err}"
                    ) from None
                reason = f"unreadable record at byte {pos}: {err}"
                found = self._resync(data, pos + 1, reason, last_ns[0])
                pos = found if lenient else None
                continue
            footer = False
            for record in records:
                if isinstance(record, Message):
                    yield from self._message(record, pending, last_ns)
                else:
                    footer = self._keep(record, data, pos) or footer
            if footer:
                if data[end : end + len(_MAGIC)] != _MAGIC:
                    self._note("no MCAP magic after the footer", end, len(data), last_ns[0])
                elif not self.damage:
                    self.complete = True
                break
            pos = end
        if not self.header and not self.channels and not self.counts:
            raise RecordingError(f"{self.path} is not an MCAP file: no readable record")
        for message in pending:
            channel = self.channels.get(message.channel_id)
            if channel is None:
                self.orphans += 1
                continue
            self.counts[message.channel_id] = self.counts.get(message.channel_id, 0) + 1
            yield channel, message
        if self.orphans and not lenient:
            raise RecordingError(
                f"{self.path}: {self.orphans} messages on channels the file never defines"
            )

    def _message(
        self, record: Message, pending: list[Message], last_ns: list[int | None]
    ) -> Iterator[tuple[Channel, Message]]:
        channel = self.channels.get(record.channel_id)
        if channel is None:  # its channel was in a damaged chunk; the summary may repeat it
            pending.append(record)
            return
        self.counts[record.channel_id] = self.counts.get(record.channel_id, 0) + 1
        if self.damage and self.damage[-1].after_ns is None:
            self.damage[-1].after_ns = record.log_time
        last_ns[0] = record.log_time
        yield channel, record

    def _keep(self, record: McapRecord, data: bytes, pos: int) -> bool:
        """Keep a non-message record; True for the footer. The first definition wins."""
        if isinstance(record, Header):
            self.header = self.header or record
        elif isinstance(record, Schema):
            self.schemas.setdefault(record.id, record)
        elif isinstance(record, Channel):
            self.channels.setdefault(record.id, record)
        elif isinstance(record, Metadata):
            self.metadata.setdefault(record.name, dict(record.metadata))
        elif isinstance(record, Statistics):
            self.statistics = self.statistics or record
        elif isinstance(record, DataEnd):
            crc = record.data_section_crc
            if crc and not self.damage and zlib.crc32(data[:pos]) != crc:
                self._note("the data section's CRC does not match", 0, pos, None)
        elif isinstance(record, Footer):
            return True
        return False

    def _note(self, reason: str, start: int | None = None, end: int | None = None,
              before_ns: int | None = None) -> None:
        self.error = self.error or reason
        if start is not None and end is not None:
            self.damage.append(Damage(start, end, reason, before_ns))

    def _resync(self, data: bytes, start: int, reason: str, before_ns: int | None) -> int | None:
        """The offset of the next record from ``start`` on that parses exactly, noting the
        damage before it; None if there is none (the rest of the file is lost)."""
        found: int | None = None
        for match in _RESYNC.finditer(data, start):
            try:
                _parse_at(data, match.start(), exact=True)
            except _Unreadable:
                continue
            found = match.start()
            break
        damaged_from = max(start - 1, 0)
        self._note(reason, damaged_from, len(data) if found is None else found, before_ns)
        return found


def _parse_at(data: bytes, pos: int, *, exact: bool) -> tuple[list[McapRecord], int]:
    """The records of the record at ``pos`` (a chunk's inner records) and the offset after it.

    Raises _Unreadable for a record that runs past the end of the file, does not
    parse, consumes other than its length (with ``exact``; less than it otherwise)
    or is a chunk whose CRC does not check.
    """
    if pos + _PREFIX > len(data):
        raise _Unreadable(f"{len(data) - pos} bytes left, a record takes at least {_PREFIX}")
    opcode, length = struct.unpack_from("<BQ", data, pos)
    start, end = pos + _PREFIX, pos + _PREFIX + length
    if end > len(data):
        raise _Unreadable(f"record length {length} runs past the end of the file")
    if opcode == Opcode.CHUNK:
        return _chunk_records(data, start, end, exact), end
    if opcode not in _KNOWN:
        if exact:
            raise _Unreadable(f"unknown opcode {opcode:#04x}")
        return [], end  # a record of a later MCAP version: skipped, as the format says
    if exact and opcode == Opcode.MESSAGE:
        raise _Unreadable("a message outside a chunk")
    if exact and opcode == Opcode.FOOTER and data[end : end + len(_MAGIC)] != _MAGIC:
        raise _Unreadable("a footer without the MCAP magic after it")
    stream = ReadDataStream(BytesIO(data[start:end]))
    try:
        if opcode == Opcode.MESSAGE:
            record: McapRecord | None = Message.read(stream, length)
        else:
            reader = _RECORD_CLASSES.get(Opcode(opcode))
            record = reader(stream) if reader is not None else None
            if reader is None:  # an index or summary offset: checked, not kept
                _index_record(Opcode(opcode), stream)
    except _PARSE_ERRORS as err:
        what = Opcode(opcode).name.lower()
        raise _Unreadable(f"{what} record: {err or type(err).__name__}") from None
    if stream.count > length or (exact and stream.count != length):
        raise _Unreadable(f"{Opcode(opcode).name.lower()} record of the wrong length")
    return ([record] if record is not None else []), end


def _index_record(opcode: Opcode, stream: ReadDataStream) -> None:
    from mcap import records

    classes: dict[Opcode, Any] = {
        Opcode.MESSAGE_INDEX: records.MessageIndex,
        Opcode.CHUNK_INDEX: records.ChunkIndex,
        Opcode.METADATA_INDEX: records.MetadataIndex,
        Opcode.SUMMARY_OFFSET: records.SummaryOffset,
        Opcode.ATTACHMENT: records.Attachment,
        Opcode.ATTACHMENT_INDEX: records.AttachmentIndex,
    }
    classes[opcode].read(stream)


def _chunk_records(data: bytes, start: int, end: int, exact: bool) -> list[McapRecord]:
    length = end - start
    if length < _CHUNK_FIXED:
        raise _Unreadable(f"chunk record of {length} bytes")
    t0, t1, size, crc, name_len = struct.unpack_from("<QQQII", data, start)
    at = start + 8 + 8 + 8 + 4 + 4
    if at + name_len + 8 > end:
        raise _Unreadable("chunk compression name runs past the record")
    compression = data[at : at + name_len]
    (records_len,) = struct.unpack_from("<Q", data, at + name_len)
    at += name_len + 8
    used = at - start + records_len
    if used > length or (exact and used != length):
        raise _Unreadable(f"chunk records length {records_len} does not fit the record")
    if compression not in (b"", b"lz4", b"zstd"):
        raise _Unreadable(f"unknown chunk compression {compression[:16]!r}")
    if compression == b"" and size != records_len:
        raise _Unreadable("uncompressed chunk whose sizes disagree")
    if size > _MAX_EXPANSION * max(records_len, 1):
        raise _Unreadable(f"chunk claims {size} bytes uncompressed from {records_len}")
    chunk = Chunk(compression=compression.decode(), data=data[at : at + records_len],
                  message_start_time=t0, message_end_time=t1, uncompressed_crc=crc,
                  uncompressed_size=size)
    try:
        return breakup_chunk(chunk, validate_crc=True)
    except _PARSE_ERRORS as err:
        raise _Unreadable(f"chunk: {err or type(err).__name__}") from None
