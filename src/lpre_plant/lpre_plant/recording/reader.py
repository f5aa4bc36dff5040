"""The readers of a recording: its messages (`iter_raw`), a description of it
(`read_info`), and the vector topics and /clock as numpy arrays (`read_vectors`,
`read_clock`).

Each reads the file in one pass (`lpre_plant.recording.scan.McapScan`) and
refuses a truncated file (its writer was killed) unless ``allow_truncated``.
This module imports no rclpy.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import yaml
from mcap.records import Statistics

from lpre_plant.errors import MessageError, RecordingError
from lpre_plant.graph import contract as itf
from lpre_plant.recording.cdr import decode_clock_ns, decode_vector
from lpre_plant.recording.layout import METADATA_KEY, METADATA_NAME, NS_PER_S, VECTOR_TYPE
from lpre_plant.recording.qos import OfferedQos, parse_offered_qos
from lpre_plant.recording.scan import McapScan

__all__ = [
    "BagInfo",
    "ChannelInfo",
    "ClockSeries",
    "RawMessage",
    "VectorSeries",
    "iter_raw",
    "read_clock",
    "read_info",
    "read_vectors",
]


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


def _selected(topics: Iterable[str] | str | None) -> frozenset[str] | None:
    if topics is None:
        return None
    if isinstance(topics, str):
        return frozenset([topics])
    return frozenset(topics)


def _check_topics(scan: McapScan, wanted: frozenset[str] | None) -> None:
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
    scan = McapScan(Path(path))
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
    scan = McapScan(Path(path))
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
    scan = McapScan(Path(path))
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
    contract = itf.VECTOR_TOPICS.get(topic)
    if label is None:
        names = contract.names if contract else ()
    else:
        names = _names_from_label(label, topic)
    if check_contract and contract is not None and names != contract.names:
        raise RecordingError(
            f"{topic}: recorded element names {names} differ from the contract's {contract.names}"
        )
    rows = sorted(rows, key=lambda row: row[0])  # stable: ties keep arrival order
    t_log = np.array([row[0] for row in rows], dtype=np.int64) / NS_PER_S
    stacked = np.array([row[1] for row in rows]).reshape(len(rows), 1 + len(names))
    return VectorSeries(topic, names, t_log, stacked[:, 0].copy(), stacked[:, 1:].copy())


def read_clock(path: str | os.PathLike[str], *, allow_truncated: bool = False) -> ClockSeries:
    """The recorded /clock in log-time order [s]."""
    pairs = sorted(
        (msg.log_time_ns, decode_clock_ns(msg.data))
        for msg in iter_raw(path, itf.TOPIC_CLOCK, allow_truncated=allow_truncated)
    )
    array = np.array(pairs, dtype=np.int64).reshape(len(pairs), 2) / NS_PER_S
    return ClockSeries(t_log=array[:, 0].copy(), t=array[:, 1].copy())
