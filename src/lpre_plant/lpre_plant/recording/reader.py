"""The readers of a recording: its messages (`iter_raw`), a description of it
(`read_info`), and the vector topics and /clock as numpy arrays (`read_vectors`,
`read_clock`).

Each reads the file in one pass (`lpre_plant.recording.scan.McapScan`) and
refuses a truncated or damaged file (its writer was killed, a byte changed)
unless ``allow_truncated``, which reads every readable record. `read_vectors`
and `read_clock` apply the nodes' own checks: a message a node would drop is skipped and
counted per cause (`VectorSeries.skipped`), never fatal. For a topic of the contract
that is the nodes' own `lpre_plant.graph.admission.Admission`: the contract's
`unpack`, the owner's code when the file holds the run's key (the recorder's
``lpre_run`` metadata record, `RUN_METADATA`) and the stamps as a reader of the whole
run sees them (`ReaderStamps`: within 0 <= t <= 1e6 s, never
going back, a stream's stamp taken once). This module imports no rclpy.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import yaml
from mcap.records import Statistics

from lpre_plant.errors import MessageError, RecordingError
from lpre_plant.graph import contract as itf
from lpre_plant.graph.admission import Admission, Cause, NonDecreasing
from lpre_plant.graph.authentication import RUN_KEY_BYTES, decode_run_key
from lpre_plant.recording.cdr import decode_clock_ns, decode_vector_message, plausible_ns
from lpre_plant.recording.layout import (
    MAX_PLAUSIBLE_TIME_NS,
    MAX_PLAUSIBLE_TIME_S,
    METADATA_KEY,
    METADATA_NAME,
    NS_PER_S,
    VECTOR_TYPE,
)
from lpre_plant.recording.qos import OfferedQos, parse_offered_qos
from lpre_plant.recording.scan import Damage, McapScan

__all__ = [
    "LEGACY_STATUS_NAMES",
    "PRE_PHASE_STATUS_NAMES",
    "RUN_KEY_FIELD",
    "RUN_METADATA",
    "SKIP_CAUSES",
    "ReaderStamps",
    "BagInfo",
    "ChannelInfo",
    "ClockSeries",
    "RawMessage",
    "VectorSeries",
    "iter_raw",
    "read_clock",
    "read_info",
    "read_vectors",
    "run_key",
]


#: Why `read_vectors` and `read_clock` skip a message: its bytes do not decode (a label
#: that is not UTF-8 too), the contract's `unpack` refuses it (size, labels, layout,
#: non-finite values), its stamp or log time is outside 0 <= t <= 1e6 s, and the
#: admission's causes (`lpre_plant.graph.admission.Cause`): no code, another node's or
#: one that does not check (a file with the run's key), a stream's stamp seen already, a
#: stamp older than the last taken (in arrival order, as the nodes see them).
SKIP_CAUSES = ("undecodable", "refused", "stamp out of span", "log time out of span",
               Cause.UNSIGNED.value, Cause.FOREIGN.value, Cause.BAD_CODE.value,
               Cause.DUPLICATE.value, Cause.PAST.value)
#: The MCAP metadata record the recorder writes at start in a keyed graph, and its field
#: holding the run's key (hex): the readers check the owners' codes with it.
RUN_METADATA = "lpre_run"
RUN_KEY_FIELD = "key"
#: /lpre/controller_status before it carried ``reference_t`` (read as recorded).
LEGACY_STATUS_NAMES: tuple[str, ...] = itf.CONTROLLER_STATUS_NAMES[:7]
#: /lpre/controller_status with ``reference_t`` but before ``phase`` (read as recorded).
PRE_PHASE_STATUS_NAMES: tuple[str, ...] = itf.CONTROLLER_STATUS_NAMES[:8]
#: The readers' words for the admission's causes where they had their own before.
_CAUSE_WORDS = {Cause.MALFORMED: "refused", Cause.NON_FINITE: "refused",
                Cause.OUT_OF_SPAN: "stamp out of span"}
#: Topics whose stamps are events (a new value may share a stamp): the rest are streams.
_EVENT_TOPICS = frozenset({itf.TOPIC_REFERENCE, itf.TOPIC_SETPOINT})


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
    damage: tuple[Damage, ...] = ()
    problem: str = ""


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
        try:
            rosbag2 = yaml.safe_load(scan.metadata[METADATA_NAME][METADATA_KEY])
        except yaml.YAMLError:
            rosbag2 = None  # a damaged record: described as absent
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
        damage=tuple(scan.damage),
        problem=scan.problem(),
    )


@dataclass(frozen=True)
class VectorSeries:
    """The messages of one vector topic as arrays, in log-time order.

    ``t_log`` [s] is the recorded log time; ``t`` [s] is ``data[0]`` of each
    message (the simulation time it holds, equal to ``t_log`` in files of the
    recorder); ``data`` (N, k) holds the vector elements in the order of
    ``names`` (the label's names after ``t``). ``skipped`` counts the messages
    left out per cause (`SKIP_CAUSES`); ``first_skipped`` says why the first was.
    """

    topic: str
    names: tuple[str, ...]
    t_log: np.ndarray
    t: np.ndarray
    data: np.ndarray
    skipped: Mapping[str, int] = field(default_factory=lambda: MappingProxyType({}))
    first_skipped: str = ""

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
    """The recorded /clock: log time and clock value per message [s]; ``skipped``
    counts the messages left out (undecodable, or a time out of the plausible span)."""

    t_log: np.ndarray
    t: np.ndarray
    skipped: int = 0


@dataclass
class ReaderStamps(NonDecreasing):
    """The stamps of one topic as a reader of the whole run sees them, in arrival order:
    within the plausible span, never older than the last taken, and for a stream
    (``strict``) each stamp once, whatever its values (`NonDecreasing` takes a new value at
    the same stamp, as an event topic's subscriber does)."""

    strict: bool = True

    def check(self, t: float, v: np.ndarray) -> tuple[Cause, str] | None:
        if self.strict and self.last is not None and t == self.last[0]:
            return Cause.DUPLICATE, f"stamp {t:.6f} s again"
        return super().check(t, v)


def _no_time() -> float | None:
    return None


def reader_stamps(topic: str) -> ReaderStamps:
    """The `ReaderStamps` of a topic of the contract."""
    return ReaderStamps(_no_time, t_min=0.0, t_max=MAX_PLAUSIBLE_TIME_S,
                        strict=topic not in _EVENT_TOPICS)


def run_key(metadata: Mapping[str, Mapping[str, str]]) -> bytes | None:
    """The run's key from a recording's metadata records (None: an unkeyed run's file).
    RecordingError for a key that is not `RUN_KEY_BYTES` bytes of hex (a damaged record:
    no code could be checked)."""
    text = metadata.get(RUN_METADATA, {}).get(RUN_KEY_FIELD)
    if text is None:
        return None
    key = decode_run_key(str(text))
    if key is None:
        raise RecordingError(f"the recording's {RUN_METADATA} record holds no usable run key "
                             f"({len(text)} characters, expected {2 * RUN_KEY_BYTES} hex "
                             f"digits)")
    return key


def _names_from_label(label: str) -> tuple[str, ...] | None:
    parts = tuple(label.split(",")) if label else ()
    return parts[1:] if parts and parts[0] == "t" else None


@dataclass
class _TopicRows:
    """The decodable messages of one topic, before the contract's checks."""

    messages: list[tuple[int, Any]] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)
    first_skipped: str = ""

    def skip(self, cause: str, why: str) -> None:
        self.skipped[cause] = self.skipped.get(cause, 0) + 1
        self.first_skipped = self.first_skipped or why


def read_vectors(
    path: str | os.PathLike[str],
    topics: Iterable[str] | str | None = None,
    *,
    allow_truncated: bool = False,
    check_contract: bool = True,
) -> dict[str, VectorSeries]:
    """Every Float64MultiArray topic of ``topics`` (all if None) as a `VectorSeries`.

    Each message goes through the nodes' check, `lpre_plant.graph.contract.unpack`,
    against the contract's names for a topic of the contract (with
    ``check_contract``), else against the label most of the topic's messages
    carry; a message it refuses, one that does not decode and one whose stamp
    or log time is outside 0 <= t <= 1e6 s is skipped and counted
    (`VectorSeries.skipped`). Errors: a requested topic that is missing or of
    another type, and a truncated or damaged file unless ``allow_truncated``.
    """
    scan = McapScan(Path(path))
    wanted = _selected(topics)
    rows: dict[str, _TopicRows] = {}
    for channel, message in scan.messages(allow_truncated):
        topic = channel.topic
        if (wanted is not None and topic not in wanted) or scan.msgtype(channel) != VECTOR_TYPE:
            continue
        entry = rows.setdefault(topic, _TopicRows())
        if not 0 <= message.log_time <= MAX_PLAUSIBLE_TIME_NS:
            entry.skip("log time out of span", f"log time {message.log_time} ns")
            continue
        try:
            entry.messages.append((message.log_time, decode_vector_message(message.data)))
        except MessageError as err:
            entry.skip("undecodable", str(err))
    _check_topics(scan, wanted)
    types = {channel.topic: scan.msgtype(channel) for channel in scan.channels.values()}
    if wanted is None:
        wanted = frozenset(topic for topic, msgtype in types.items() if msgtype == VECTOR_TYPE)
    wrong = {topic: types[topic] for topic in wanted if types[topic] != VECTOR_TYPE}
    if wrong:
        raise RecordingError(f"not {VECTOR_TYPE} topics: {wrong}")
    key = run_key(scan.metadata)
    return {
        topic: _series(topic, rows.get(topic, _TopicRows()), check_contract, key)
        for topic in sorted(wanted)
    }


def _labels(entry: _TopicRows) -> Counter[str]:
    """How many of a topic's recorded messages carry each first-dim label."""
    return Counter(msg.layout.dim[0].label for _, msg in entry.messages if msg.layout.dim)


def _period_names(entry: _TopicRows) -> tuple[str, ...] | None:
    """The element names of a recorded /lpre/valve_angles_period when its most common
    label is a control period's of some tick count (`contract.period_angle_names`: a run
    with another tick than the default's names its own count), else None."""
    labels = _labels(entry)
    for label, _ in labels.most_common(1):
        names = _names_from_label(label)
        per = len(itf.ANGLE_NAMES)
        if names and len(names) % per == 0 and names == itf.period_angle_names(
                len(names) // per):
            return names
    return None


def _expected_names(topic: str, entry: _TopicRows, check_contract: bool) -> tuple[str, ...]:
    contract = itf.VECTOR_TOPICS.get(topic)
    if check_contract and contract is not None:
        if topic == itf.TOPIC_ANGLES_PERIOD and (names := _period_names(entry)):
            return names
        if topic == itf.TOPIC_CONTROLLER_STATUS:
            for older in (LEGACY_STATUS_NAMES, PRE_PHASE_STATUS_NAMES):
                if _mostly_labelled(entry, older):
                    return older
        return contract.names
    labels = _labels(entry)
    for label, _ in labels.most_common():
        names = _names_from_label(label)
        if names:
            return names
    return contract.names if contract is not None else ()


def _mostly_labelled(entry: _TopicRows, names: tuple[str, ...]) -> bool:
    """A status topic recorded by an older controller: most messages carry the label of
    these (older) names."""
    labels = _labels(entry)
    top = labels.most_common(1)
    return bool(top) and top[0][0] == itf.label_for(names)


def _series(topic: str, entry: _TopicRows, check_contract: bool,
            key: bytes | None) -> VectorSeries:
    names = _expected_names(topic, entry, check_contract)
    contract = itf.VECTOR_TOPICS.get(topic)
    # the nodes' admission, less the physical ranges: in a keyed file the owner's code
    # proves the values the owner published, which a reader keeps as recorded
    contract_names = contract is not None and (
        names == contract.names or topic == itf.TOPIC_ANGLES_PERIOD and bool(names))
    admission = (Admission(topic, key, reader_stamps(topic), check_range=False, names=names)
                 if check_contract and contract_names else None)
    kept: list[tuple[int, float, np.ndarray]] = []
    for log_time, msg in entry.messages:  # arrival order: what the nodes saw
        if admission is not None:
            verdict = admission.admit(msg)
            if isinstance(verdict[0], Cause):
                entry.skip(_CAUSE_WORDS.get(verdict[0], verdict[0].value), str(verdict[1]))
                continue
            t, values = verdict
            kept.append((log_time, float(t), values))
            continue
        try:
            t, values = itf.unpack(msg, names, topic=topic)
        except MessageError as err:
            entry.skip("refused", str(err))
            continue
        if plausible_ns(t) is None:
            entry.skip("stamp out of span", f"stamp {t!r} s on {topic}")
            continue
        kept.append((log_time, t, values))
    kept.sort(key=lambda row: row[0])  # stable: ties keep arrival order
    t_log = np.array([row[0] for row in kept], dtype=np.int64) / NS_PER_S
    stamps = np.array([row[1] for row in kept], dtype=np.float64)
    data = np.array([row[2] for row in kept], dtype=np.float64).reshape(len(kept), len(names))
    return VectorSeries(topic, names, t_log, stamps, data, MappingProxyType(dict(entry.skipped)),
                        entry.first_skipped)


def read_clock(path: str | os.PathLike[str], *, allow_truncated: bool = False) -> ClockSeries:
    """The recorded /clock in log-time order [s], without the messages that do not
    decode or whose time or log time is outside 0 <= t <= 1e6 s (counted)."""
    pairs = []
    skipped = 0
    for msg in iter_raw(path, itf.TOPIC_CLOCK, allow_truncated=allow_truncated):
        try:
            clock_ns = decode_clock_ns(msg.data)
        except MessageError:
            skipped += 1
            continue
        if not (0 <= clock_ns <= MAX_PLAUSIBLE_TIME_NS and 0 <= msg.log_time_ns
                <= MAX_PLAUSIBLE_TIME_NS):
            skipped += 1
            continue
        pairs.append((msg.log_time_ns, clock_ns))
    pairs.sort()
    array = np.array(pairs, dtype=np.int64).reshape(len(pairs), 2) / NS_PER_S
    return ClockSeries(t_log=array[:, 0].copy(), t=array[:, 1].copy(), skipped=skipped)
