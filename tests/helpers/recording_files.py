"""Recordings written without ROS for the recording tests, and the checks of what they hold.

`write_recording` writes, with `BagWriter`, the file the recorder would write
of what tests/helpers/recording_peer.py publishes; `check_layout` checks a
file's rosbag2 layout with the mcap library's summary and `read_with_rosbags`
reads it with rosbags, two readers that share no code with the writer.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import yaml
from mcap.reader import make_reader
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader

from lpre_plant.graph import contract as itf
from lpre_plant.recording.layout import msgtype_for
from lpre_plant.recording.qos import OfferedQos
from lpre_plant.recording.schemas import type_hash
from lpre_plant.recording.writer import BagWriter
from recording_peer import REFERENCE_T_S, STREAM_TOPICS, clock_message, expected_values

__all__ = [
    "ALL_PEER_TOPICS",
    "DAMAGES",
    "damaged_copy",
    "record_offsets",
    "check_layout",
    "check_vector_messages",
    "fill_recording",
    "ns",
    "read_with_rosbags",
    "vector_bytes",
    "write_recording",
]

ALL_PEER_TOPICS = (itf.TOPIC_CLOCK, itf.TOPIC_REFERENCE, *STREAM_TOPICS)


def ns(t: float) -> int:
    return round(t * 1e9)


def vector_bytes(topic: str, t: float) -> bytes:
    names = itf.VECTOR_TOPICS[topic].names
    return serialize_message(itf.pack(t, expected_values(topic, t), names))


def write_recording(path: Path, ticks: int, tick_s: float = 0.01, **writer_options) -> Path:
    """A recording as the peer publisher would produce it, written without ROS."""
    with BagWriter(path, **writer_options) as writer:
        fill_recording(writer, ticks, tick_s)
    return path


def fill_recording(writer: BagWriter, ticks: int, tick_s: float) -> None:
    for topic in ALL_PEER_TOPICS:
        spec = OfferedQos.from_spec(itf.qos_for(topic))
        writer.add_topic(topic, msgtype_for(topic), [spec])
    writer.write(itf.TOPIC_REFERENCE, ns(REFERENCE_T_S), vector_bytes(itf.TOPIC_REFERENCE, 1.25))
    for k in range(ticks):
        t = 1.5 + k * tick_s
        writer.write(itf.TOPIC_CLOCK, ns(t), serialize_message(clock_message(t)))
        for topic in (itf.TOPIC_STATE, itf.TOPIC_OUTPUTS):
            writer.write(topic, ns(t), vector_bytes(topic, t))
        if k % 10 == 0:
            writer.write(itf.TOPIC_SECTIONS_CMD, ns(t), vector_bytes(itf.TOPIC_SECTIONS_CMD, t))


def read_with_rosbags(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, object]]]]:
    """(topic -> type, topic -> [(log time, message)]) by the rosbags reader."""
    messages: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([path]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            messages.setdefault(connection.topic, []).append((timestamp, msg))
    return types, messages


def check_vector_messages(messages: list[tuple[int, object]], topic: str) -> None:
    """Every message holds the peer's values and is logged at its data[0]."""
    label = itf.VECTOR_TOPICS[topic].label
    for log_time, msg in messages:
        data = np.asarray(msg.data)
        assert msg.layout.dim[0].label == label
        assert log_time == ns(data[0])
        np.testing.assert_array_equal(data[1:], expected_values(topic, data[0]))


def check_layout(path: Path) -> None:
    """Profile, encodings, channel metadata, indexes, statistics, rosbag2 metadata."""
    with path.open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        schemas = {s.name: s for s in summary.schemas.values()}
        assert {s.encoding for s in schemas.values()} == {"ros2msg"}
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            msgtype = summary.schemas[channel.schema_id].name
            assert channel.metadata["topic_type_hash"] == type_hash(msgtype)
            assert yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert summary.chunk_indexes
        assert all(index.message_index_offsets for index in summary.chunk_indexes)
        assert "rosbag2" in [m.name for m in summary.metadata_indexes]
        (metadata,) = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        info = yaml.safe_load(metadata.metadata["serialized_metadata"])
    stats = summary.statistics
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["message_count"] == stats.message_count
    assert info["starting_time"]["nanoseconds_since_epoch"] == stats.message_start_time
    assert info["duration"]["nanoseconds"] == stats.message_end_time - stats.message_start_time
    by_topic = {e["topic_metadata"]["name"]: e for e in info["topics_with_message_count"]}
    for channel_id, channel in summary.channels.items():
        entry = by_topic[channel.topic]
        assert entry["message_count"] == stats.channel_message_counts.get(channel_id, 0)
        assert entry["topic_metadata"]["type"] == summary.schemas[channel.schema_id].name



def record_offsets(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of the top-level records of an intact MCAP file."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        out.append((pos, opcode, length))
        if opcode == 0x02:  # footer
            break
        pos += 9 + length
    return out


def _flip(data: bytes, offset: int, mask: int = 0xFF) -> bytes:
    return data[:offset] + bytes([data[offset] ^ mask]) + data[offset + 1 :]


def _chunk(data: bytes, index: int) -> tuple[int, int, int]:
    return [r for r in record_offsets(data) if r[1] == 0x06][index]


#: name -> how to damage the bytes of an intact recording of several chunks.
DAMAGES = {
    "magic": lambda d: _flip(d, 3),
    "header": lambda d: _flip(d, 8 + 9 + 2),  # the header's profile length
    "record-length": lambda d: _flip(d, _chunk(d, 1)[0] + 6),  # a chunk length x 2^40
    "chunk": lambda d: _flip(d, _chunk(d, 1)[0] + 300),  # a byte of a chunk's messages
    "cut": lambda d: d[: len(d) // 2],
    "empty": lambda d: b"",
    "text": lambda d: b"this is not a recording\n" * 40,
}


def damaged_copy(intact: Path, name: str, folder: Path) -> Path:
    """``folder/NAME.mcap``: ``intact`` damaged as `DAMAGES` [name] says."""
    path = folder / f"{name}.mcap"
    path.write_bytes(DAMAGES[name](intact.read_bytes()))
    return path
