"""Recordings of the bench: MCAP files laid out the way rosbag2's MCAP storage writes them.

A recording is one ``.mcap`` file with

* profile ``ros2``; one schema per message type, encoding ``ros2msg``, whose
  text is the type's ``.msg`` file followed by the ``.msg`` file of every type
  it depends on, each after a line of 80 ``=`` and a ``MSG: pkg/Type`` line
  (the message packages' own files, found under ``share/``);
* one channel per topic, message encoding ``cdr``, channel metadata
  ``offered_qos_profiles`` (the publishers' QoS as rosbag2's YAML list) and
  ``topic_type_hash`` (``RIHS01_...``);
* messages whose log time and publish time are the *simulation* time in ns
  (``data[0]`` of a vector, the value of a /clock message);
* chunk and message indexes, a Statistics record, and a ``rosbag2``
  Metadata record whose ``serialized_metadata`` is the bag's metadata YAML
  (rosbag2 version 9), so ``ros2 bag info``, Foxglove and rosbags read it.

This module imports no rclpy: `BagWriter` writes such a file from serialized
messages, `read_vectors` / `read_clock` / `iter_raw` / `read_info` read one
back (numpy arrays per topic), and `recover` rewrites the readable part of a
file whose writer was killed into a complete file.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import re
import struct
import sys
import warnings
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from types import MappingProxyType
from typing import IO, Any

import numpy as np
import yaml
from mcap.exceptions import InvalidMagic, McapError
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from lpre_plant import __version__
from lpre_plant.errors import MessageError, RecordingError
from lpre_plant.graph import contract as interfaces

__all__ = [
    "CLOCK_TYPE",
    "DEFAULT_CHUNK_SIZE",
    "INFINITE_NS",
    "VECTOR_TYPE",
    "BagInfo",
    "BagSummary",
    "BagWriter",
    "ChannelInfo",
    "ClockSeries",
    "OfferedQos",
    "RawMessage",
    "RecoveryResult",
    "TruncatedRecordingWarning",
    "VectorSeries",
    "decode_clock_ns",
    "decode_vector",
    "iter_raw",
    "message_definition",
    "message_time_ns",
    "msgtype_for",
    "parse_offered_qos",
    "read_clock",
    "read_info",
    "read_vectors",
    "recover",
    "type_hash",
]

VECTOR_TYPE = "std_msgs/msg/Float64MultiArray"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
PROFILE = "ros2"
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"
METADATA_NAME = "rosbag2"
METADATA_KEY = "serialized_metadata"
#: rosbag2's metadata version whose YAML this module writes (Jazzy's).
ROSBAG2_VERSION = 9
#: Chunk size [bytes]: small, so a killed recorder loses little.
DEFAULT_CHUNK_SIZE = 64 * 1024
#: rmw's "infinite" duration, as a publisher's QoS reports it [ns].
INFINITE_NS = 2**63 - 1
_NS_PER_S = 1_000_000_000
_MAX_LOG_TIME_NS = 2**64 - 1


class TruncatedRecordingWarning(UserWarning):
    """A recording ends before its footer (its writer was killed); only the
    complete chunks before the cut were read."""


def msgtype_for(topic: str) -> str:
    """The message type of a topic of the graph (``/clock`` or a vector topic)."""
    if topic == interfaces.TOPIC_CLOCK:
        return CLOCK_TYPE
    if topic in interfaces.VECTOR_TOPICS:
        return VECTOR_TYPE
    known = ", ".join([interfaces.TOPIC_CLOCK, *interfaces.VECTOR_TOPICS])
    raise RecordingError(f"unknown topic {topic!r}: not in the topic contract ({known})")


# --- message definitions and type hashes ---------------------------------------

# A field's type at the start of a .msg line ("pkg/Type" in "pkg/Type[] name"); the
# same rule rosbag2 applies to collect a definition's dependencies.
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVE_TYPES = frozenset(
    {
        "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
        "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring",
    }
)  # fmt: skip
_DEFINITION_SEPARATOR = "=" * 80
_MAX_DEFINITION_DEPTH = 50


def _split_msgtype(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split("/")
    if len(parts) == 2 and all(parts):
        return parts[0], "msg", parts[1]
    if len(parts) == 3 and all(parts):
        return parts[0], parts[1], parts[2]
    raise RecordingError(f"message type {msgtype!r} is not 'package/Type' or 'package/msg/Type'")


def _share_dirs(package: str) -> list[Path]:
    """Where the ``share/<package>`` directory of an installed message package may be.

    The AMENT_PREFIX_PATH prefixes (a sourced ROS install), the interpreter's
    prefixes (the ROS wheels put ``share/`` into the venv) and the prefix that
    holds the package's Python module.
    """
    prefixes: list[Path] = [
        Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p
    ]
    prefixes += [Path(sys.prefix), Path(sys.base_prefix)]
    spec = importlib.util.find_spec(package)
    if spec is not None and spec.submodule_search_locations:
        module_dir = Path(next(iter(spec.submodule_search_locations)))
        # <prefix>/lib/pythonX.Y/site-packages/<package>
        if len(module_dir.parents) > 3:
            prefixes.append(module_dir.parents[3])
    seen: list[Path] = []
    for prefix in prefixes:
        share = prefix / "share" / package
        if share not in seen:
            seen.append(share)
    return seen


def _interface_file(package: str, namespace: str, name: str, suffix: str) -> Path:
    tried = []
    for share in _share_dirs(package):
        candidate = share / namespace / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
        tried.append(str(candidate))
    raise RecordingError(
        f"no {suffix} file for {package}/{namespace}/{name}; looked in: {', '.join(tried)}"
    )


def _dependencies(text: str, package: str) -> set[str]:
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        type_name = match.group(1)
        if type_name in _PRIMITIVE_TYPES:
            continue
        found.add(type_name if "/" in type_name else f"{package}/{type_name}")
    return found


@cache
def message_definition(msgtype: str) -> str:
    """The ``ros2msg`` schema text of ``msgtype`` as rosbag2 stores it.

    The type's own ``.msg`` text, then for each type it uses (depth first,
    each once, in sorted order per level) a newline, 80 ``=``, ``MSG:
    pkg/Type`` and that type's text. Raises RecordingError when a ``.msg``
    file is not installed.
    """
    seen: set[str] = set()

    def expand(package: str, namespace: str, name: str, depth: int) -> str:
        if depth <= 0:
            raise RecordingError(f"message definition of {msgtype} nests too deeply")
        text = _interface_file(package, namespace, name, ".msg").read_text(encoding="utf-8")
        parts = [text]
        for dependency in sorted(_dependencies(text, package)):
            if dependency in seen:
                continue
            seen.add(dependency)
            parts.append(f"\n{_DEFINITION_SEPARATOR}\nMSG: {dependency}\n")
            parts.append(expand(*_split_msgtype(dependency), depth - 1))
        return "".join(parts)

    return expand(*_split_msgtype(msgtype), _MAX_DEFINITION_DEPTH)


@cache
def type_hash(msgtype: str) -> str:
    """The ``RIHS01_...`` type description hash of ``msgtype``, from its installed
    type description (``share/<pkg>/msg/<Type>.json``)."""
    package, namespace, name = _split_msgtype(msgtype)
    path = _interface_file(package, namespace, name, ".json")
    full_name = f"{package}/{namespace}/{name}"
    try:
        hashes = json.loads(path.read_text(encoding="utf-8"))["type_hashes"]
        return next(h["hash_string"] for h in hashes if h["type_name"] == full_name)
    except (ValueError, KeyError, TypeError, StopIteration) as err:
        raise RecordingError(f"{path} holds no type hash for {full_name}: {err!r}") from err


# --- QoS as rosbag2 records it ---------------------------------------------------

_QOS_WORDS = MappingProxyType(
    {
        "history": ("system_default", "keep_last", "keep_all", "unknown"),
        "reliability": ("system_default", "reliable", "best_effort", "unknown", "best_available"),
        "durability": (
            "system_default", "transient_local", "volatile", "unknown", "best_available",
        ),
        "liveliness": (
            "system_default", "automatic", "manual_by_node", "manual_by_topic", "unknown",
            "best_available",
        ),
    }
)  # fmt: skip
_QOS_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


@dataclass(frozen=True)
class OfferedQos:
    """One publisher's QoS profile, in rosbag2's words (``keep_last``, ``reliable``...).

    Durations are in ns; `INFINITE_NS` is rmw's "infinite". A profile that a
    publisher reports through the graph has history ``unknown`` and depth 0,
    as in bags recorded by rosbag2.
    """

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = "automatic"
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self) -> None:
        for key, words in _QOS_WORDS.items():
            if getattr(self, key) not in words:
                raise RecordingError(
                    f"QoS {key} must be one of {', '.join(words)}; got {getattr(self, key)!r}"
                )
        if self.depth < 0:
            raise RecordingError(f"QoS depth must be >= 0, got {self.depth}")
        for key in _QOS_DURATIONS:
            if not 0 <= getattr(self, f"{key}_ns") <= INFINITE_NS:
                raise RecordingError(f"QoS {key} must be 0..{INFINITE_NS} ns")

    @classmethod
    def from_spec(cls, spec: interfaces.QosSpec) -> OfferedQos:
        """The profile a publisher built from the contract's `QosSpec` offers."""
        return cls(
            depth=spec.depth,
            durability="transient_local" if spec.transient_local else "volatile",
        )

    def to_dict(self) -> dict[str, Any]:
        """The mapping rosbag2 writes for this profile (durations as sec/nsec)."""
        out: dict[str, Any] = {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
        }
        for key in _QOS_DURATIONS:
            sec, nsec = divmod(getattr(self, f"{key}_ns"), _NS_PER_S)
            out[key] = {"sec": sec, "nsec": nsec}
            if key == "lifespan":
                out["liveliness"] = self.liveliness
        out["avoid_ros_namespace_conventions"] = self.avoid_ros_namespace_conventions
        return out

    @classmethod
    def from_dict(cls, item: Mapping[str, Any]) -> OfferedQos:
        """Read one profile of rosbag2's YAML (version 9 words or older integers)."""
        try:
            kwargs: dict[str, Any] = {}
            for key, words in _QOS_WORDS.items():
                value = item[key]
                kwargs[key] = words[value] if isinstance(value, int) else str(value).lower()
            for key in _QOS_DURATIONS:
                value = item[key]
                kwargs[f"{key}_ns"] = min(
                    INFINITE_NS, int(value["sec"]) * _NS_PER_S + int(value["nsec"])
                )
            kwargs["depth"] = int(item["depth"])
            kwargs["avoid_ros_namespace_conventions"] = bool(
                item["avoid_ros_namespace_conventions"]
            )
        except (KeyError, IndexError, TypeError, ValueError) as err:
            raise RecordingError(f"malformed QoS profile {dict(item)!r}: {err!r}") from err
        return cls(**kwargs)


def _dump_yaml(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False)


def parse_offered_qos(text: str) -> tuple[OfferedQos, ...]:
    """The profiles of an ``offered_qos_profiles`` channel metadata value."""
    if not text.strip():
        return ()
    try:
        items = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise RecordingError(f"offered_qos_profiles is not YAML: {err}") from err
    if not isinstance(items, list):
        raise RecordingError(f"offered_qos_profiles must be a YAML list, got {items!r}")
    return tuple(OfferedQos.from_dict(item) for item in items)


# --- CDR decoding of the two message types of the graph ---------------------------


def _cdr_byte_order(raw: bytes | memoryview, what: str) -> str:
    if len(raw) < 4:
        raise MessageError(f"{what}: {len(raw)} bytes is too short for a CDR message")
    if raw[0] != 0 or raw[1] not in (0, 1):
        raise MessageError(
            f"{what}: unsupported CDR encapsulation {bytes(raw[:2]).hex()} "
            f"(expected 0000 or 0001, plain CDR)"
        )
    return "<" if raw[1] == 1 else ">"


class _CdrCursor:
    """Reads plain CDR (alignment relative to the end of the 4-byte header)."""

    def __init__(self, raw: bytes | memoryview, what: str) -> None:
        self.raw = raw
        self.what = what
        self.order = _cdr_byte_order(raw, what)
        self.pos = 4

    def align(self, size: int) -> None:
        self.pos += -(self.pos - 4) % size

    def take(self, size: int) -> int:
        start = self.pos
        if start + size > len(self.raw):
            raise MessageError(
                f"{self.what}: message ends at byte {len(self.raw)}, "
                f"expected at least {start + size}"
            )
        self.pos += size
        return start

    def uint32(self) -> int:
        self.align(4)
        return struct.unpack_from(self.order + "I", self.raw, self.take(4))[0]

    def int32(self) -> int:
        self.align(4)
        return struct.unpack_from(self.order + "i", self.raw, self.take(4))[0]

    def string(self) -> str:
        length = self.uint32()
        start = self.take(length)
        text = bytes(self.raw[start : start + length])
        return text[:-1].decode("utf-8") if text.endswith(b"\x00") else text.decode("utf-8")

    def float64s(self) -> np.ndarray:
        count = self.uint32()
        if count:
            self.align(8)
        start = self.take(8 * count)
        return np.frombuffer(self.raw, dtype=self.order + "f8", count=count, offset=start)


def decode_vector(raw: bytes | memoryview) -> tuple[str, np.ndarray]:
    """``(label of dim[0], data)`` of a serialized std_msgs/Float64MultiArray.

    ``data`` is a fresh float64 array (``data[0]`` is the simulation time by
    the contract). The label is ``""`` for a message without layout. Raises
    MessageError for a message too short or not plain CDR.
    """
    cursor = _CdrCursor(raw, "Float64MultiArray")
    labels = []
    for _ in range(cursor.uint32()):
        labels.append(cursor.string())
        cursor.uint32()  # size
        cursor.uint32()  # stride
    cursor.uint32()  # data_offset
    data = cursor.float64s().astype(np.float64, copy=True)
    return (labels[0] if labels else ""), data


def decode_clock_ns(raw: bytes | memoryview) -> int:
    """The time of a serialized rosgraph_msgs/Clock [ns]."""
    cursor = _CdrCursor(raw, "Clock")
    sec = cursor.int32()
    nanosec = cursor.uint32()
    return sec * _NS_PER_S + nanosec


def message_time_ns(msgtype: str, raw: bytes | memoryview) -> int | None:
    """The simulation time a serialized message holds [ns], or None if it holds none.

    ``data[0]`` of a vector, the clock value of a Clock. None for another
    type, an empty vector, a negative or non-finite time; MessageError for
    bytes that do not decode.
    """
    if msgtype == CLOCK_TYPE:
        ns = decode_clock_ns(raw)
    elif msgtype == VECTOR_TYPE:
        _, data = decode_vector(raw)
        if data.size == 0 or not math.isfinite(data[0]):
            return None
        ns = round(float(data[0]) * _NS_PER_S)
    else:
        return None
    return ns if 0 <= ns <= _MAX_LOG_TIME_NS else None


# --- writing ------------------------------------------------------------------------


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
    (see `recover`). The file is refused if it exists, unless ``overwrite``.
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
            "offered_qos_profiles": _dump_yaml(offered_qos) if offered_qos else "",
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
        if not 0 <= log_time_ns <= _MAX_LOG_TIME_NS:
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
                METADATA_NAME, {METADATA_KEY: _dump_yaml(self._rosbag2_metadata())}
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


# --- reading --------------------------------------------------------------------------


@dataclass(frozen=True)
class RawMessage:
    """One recorded message: its topic and type, times [ns] and CDR bytes."""

    topic: str
    msgtype: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


@dataclass(frozen=True)
class ChannelInfo:
    """A recorded topic as its schema and channel records describe it."""

    topic: str
    msgtype: str
    message_encoding: str
    schema_encoding: str
    definition: str
    offered_qos: tuple[OfferedQos, ...]
    topic_type_hash: str
    metadata: Mapping[str, str]
    message_count: int


@dataclass(frozen=True)
class BagInfo:
    """What a recording holds, from one pass over the file.

    ``complete`` is False for a file that ends before its footer (a killed
    writer); ``rosbag2`` is the decoded ``serialized_metadata`` (None if the
    file has no rosbag2 metadata record).
    """

    path: Path
    profile: str
    library: str
    channels: Mapping[str, ChannelInfo]
    message_count: int
    start_ns: int
    end_ns: int
    metadata: Mapping[str, Mapping[str, str]]
    rosbag2: Mapping[str, Any] | None
    statistics: Statistics | None
    complete: bool


@dataclass
class _Scan:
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
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ""


def _selected(topics: Iterable[str] | str | None) -> frozenset[str] | None:
    if topics is None:
        return None
    if isinstance(topics, str):
        return frozenset([topics])
    return frozenset(topics)


def _check_topics(scan: _Scan, wanted: frozenset[str] | None) -> None:
    if wanted is None:
        return
    present = {channel.topic for channel in scan.channels.values()}
    missing = sorted(wanted - present)
    if missing:
        raise RecordingError(
            f"{scan.path.name} has no topic {', '.join(missing)}; "
            f"it holds: {', '.join(sorted(present)) or 'no topics'}"
        )


def iter_raw(
    path: str | os.PathLike[str],
    topics: Iterable[str] | str | None = None,
    *,
    allow_truncated: bool = False,
) -> Iterator[RawMessage]:
    """The recorded messages of ``topics`` (all if None) in file order.

    Raises RecordingError for a missing topic (checked at the end of the
    file), a file that is not MCAP, or a truncated file unless
    ``allow_truncated`` (then a `TruncatedRecordingWarning` is issued).
    """
    scan = _Scan(Path(path))
    wanted = _selected(topics)
    for channel, message in scan.messages(allow_truncated):
        if wanted is None or channel.topic in wanted:
            yield RawMessage(
                topic=channel.topic,
                msgtype=scan.msgtype(channel),
                log_time_ns=message.log_time,
                publish_time_ns=message.publish_time,
                sequence=message.sequence,
                data=message.data,
            )
    _check_topics(scan, wanted)


def read_info(path: str | os.PathLike[str], *, allow_truncated: bool = True) -> BagInfo:
    """Header, topics, counts, times and metadata of a recording (one full pass).

    A truncated file is described (``complete`` False) unless ``allow_truncated``
    is False, which makes it an error.
    """
    scan = _Scan(Path(path))
    start = end = None
    for _, message in scan.messages(allow_truncated, warn=False):
        start = message.log_time if start is None else min(start, message.log_time)
        end = message.log_time if end is None else max(end, message.log_time)
    channels = {}
    for channel in scan.channels.values():
        schema = scan.schemas.get(channel.schema_id)
        channels[channel.topic] = ChannelInfo(
            topic=channel.topic,
            msgtype=schema.name if schema else "",
            message_encoding=channel.message_encoding,
            schema_encoding=schema.encoding if schema else "",
            definition=schema.data.decode("utf-8", "replace") if schema else "",
            offered_qos=parse_offered_qos(channel.metadata.get("offered_qos_profiles", "")),
            topic_type_hash=channel.metadata.get("topic_type_hash", ""),
            metadata=MappingProxyType(dict(channel.metadata)),
            message_count=scan.counts.get(channel.id, 0),
        )
    rosbag2 = None
    if METADATA_KEY in scan.metadata.get(METADATA_NAME, {}):
        rosbag2 = yaml.safe_load(scan.metadata[METADATA_NAME][METADATA_KEY])
    return BagInfo(
        path=scan.path,
        profile=scan.header.profile if scan.header else "",
        library=scan.header.library if scan.header else "",
        channels=MappingProxyType(channels),
        message_count=sum(scan.counts.values()),
        start_ns=start or 0,
        end_ns=end or 0,
        metadata=MappingProxyType(scan.metadata),
        rosbag2=rosbag2,
        statistics=scan.statistics,
        complete=scan.complete,
    )


@dataclass(frozen=True)
class VectorSeries:
    """The messages of one vector topic as arrays, in log-time order.

    ``t_log`` [s] is the recorded log time; ``t`` [s] is ``data[0]`` of each
    message (the simulation time it holds, equal to ``t_log`` in files of the
    recorder); ``data`` (N, k) holds the vector elements in the order of
    ``names`` (the label's names after ``t``).
    """

    topic: str
    names: tuple[str, ...]
    t_log: np.ndarray
    t: np.ndarray
    data: np.ndarray

    def __len__(self) -> int:
        return int(self.t.size)

    def column(self, name: str) -> np.ndarray:
        """The values of element ``name`` over time."""
        try:
            return self.data[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"{self.topic} has no element {name!r}; it has {self.names}") from None


@dataclass(frozen=True)
class ClockSeries:
    """The recorded /clock: log time and clock value per message [s]."""

    t_log: np.ndarray
    t: np.ndarray


def _names_from_label(label: str, topic: str) -> tuple[str, ...]:
    parts = tuple(label.split(",")) if label else ()
    if not parts or parts[0] != "t":
        raise RecordingError(f"{topic} has the label {label!r}; expected 't,<names>'")
    return parts[1:]


def read_vectors(
    path: str | os.PathLike[str],
    topics: Iterable[str] | str | None = None,
    *,
    allow_truncated: bool = False,
    check_contract: bool = True,
) -> dict[str, VectorSeries]:
    """Every Float64MultiArray topic of ``topics`` (all if None) as a `VectorSeries`.

    The names come from each message's label; with ``check_contract`` a topic
    of the contract whose names differ from `lpre_plant.graph.contract` is an
    error, as is a topic whose label or size changes, a requested topic that
    is missing or of another type, and a truncated file unless
    ``allow_truncated``.
    """
    scan = _Scan(Path(path))
    wanted = _selected(topics)
    rows: dict[str, list[tuple[int, np.ndarray]]] = {}
    labels: dict[str, str] = {}
    for channel, message in scan.messages(allow_truncated):
        topic = channel.topic
        if (wanted is not None and topic not in wanted) or scan.msgtype(channel) != VECTOR_TYPE:
            continue
        series = rows.setdefault(topic, [])
        try:
            label, data = decode_vector(message.data)
        except MessageError as err:
            raise RecordingError(f"{topic}: message {len(series)}: {err}") from err
        first = labels.setdefault(topic, label)
        if label != first or (series and data.size != series[0][1].size):
            raise RecordingError(
                f"{topic}: message {len(series)} has label {label!r} and {data.size} "
                f"values; the first had {first!r} and {series[0][1].size}"
            )
        series.append((message.log_time, data))
    _check_topics(scan, wanted)
    types = {channel.topic: scan.msgtype(channel) for channel in scan.channels.values()}
    if wanted is None:
        wanted = frozenset(topic for topic, msgtype in types.items() if msgtype == VECTOR_TYPE)
    wrong = {topic: types[topic] for topic in wanted if types[topic] != VECTOR_TYPE}
    if wrong:
        raise RecordingError(f"not {VECTOR_TYPE} topics: {wrong}")
    return {
        topic: _series(topic, rows.get(topic, []), labels.get(topic), check_contract)
        for topic in sorted(wanted)
    }


def _series(
    topic: str, rows: list[tuple[int, np.ndarray]], label: str | None, check_contract: bool
) -> VectorSeries:
    contract = interfaces.VECTOR_TOPICS.get(topic)
    if label is None:
        names = contract.names if contract else ()
    else:
        names = _names_from_label(label, topic)
    if check_contract and contract is not None and names != contract.names:
        raise RecordingError(
            f"{topic}: recorded element names {names} differ from the contract's {contract.names}"
        )
    rows = sorted(rows, key=lambda row: row[0])  # stable: ties keep arrival order
    t_log = np.array([row[0] for row in rows], dtype=np.int64) / _NS_PER_S
    stacked = np.array([row[1] for row in rows]).reshape(len(rows), 1 + len(names))
    return VectorSeries(topic, names, t_log, stacked[:, 0].copy(), stacked[:, 1:].copy())


def read_clock(path: str | os.PathLike[str], *, allow_truncated: bool = False) -> ClockSeries:
    """The recorded /clock in log-time order [s]."""
    pairs = sorted(
        (msg.log_time_ns, decode_clock_ns(msg.data))
        for msg in iter_raw(path, interfaces.TOPIC_CLOCK, allow_truncated=allow_truncated)
    )
    array = np.array(pairs, dtype=np.int64).reshape(len(pairs), 2) / _NS_PER_S
    return ClockSeries(t_log=array[:, 0].copy(), t=array[:, 1].copy())


# --- recovery ---------------------------------------------------------------------------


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
    scan = _Scan(source_path)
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


def _copy_channel(scan: _Scan, channel: Channel, writer: BagWriter) -> None:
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
