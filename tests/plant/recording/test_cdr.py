"""lpre_plant.recording.cdr: CDR decoding against rclpy's serialization."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from lpre_plant.errors import MessageError
from lpre_plant.graph import contract as itf
from lpre_plant.recording.cdr import decode_clock_ns, decode_vector, message_time_ns
from lpre_plant.recording.layout import CLOCK_TYPE, VECTOR_TYPE
from recording_files import ns, vector_bytes
from recording_peer import clock_message, expected_values


@pytest.mark.parametrize("topic", list(itf.VECTOR_TOPICS))
def test_decode_vector_matches_rclpy_serialization(topic):
    t = 1.5 + 1 / 3
    label, data = decode_vector(vector_bytes(topic, t))

    assert label == itf.VECTOR_TOPICS[topic].label
    assert data[0] == t
    np.testing.assert_array_equal(data[1:], expected_values(topic, t))
    assert message_time_ns(VECTOR_TYPE, vector_bytes(topic, t)) == ns(t)


def test_decode_clock_and_time_of_messages_without_a_time():
    raw = serialize_message(clock_message(2.000123))
    assert decode_clock_ns(raw) == 2_000_123_000
    assert message_time_ns(CLOCK_TYPE, raw) == 2_000_123_000

    empty = serialize_message(Float64MultiArray())
    assert decode_vector(empty)[0] == "" and decode_vector(empty)[1].size == 0
    assert message_time_ns(VECTOR_TYPE, empty) is None
    nan = Float64MultiArray(data=[float("nan"), 1.0])
    nan.layout.dim = [MultiArrayDimension(label="t,x", size=2, stride=2)]
    assert message_time_ns(VECTOR_TYPE, serialize_message(nan)) is None
    negative = serialize_message(itf.pack(-1.0, [0.0], ["x"]))
    assert message_time_ns(VECTOR_TYPE, negative) is None


BAD_CDR = [
    (b"\x00\x01", "too short for a CDR message"),
    (b"\x00\x07\x00\x00" + bytes(8), "unsupported CDR encapsulation 0007"),
    (vector_bytes(itf.TOPIC_STATE, 1.5)[:-8], "message ends at byte"),
]


@pytest.mark.parametrize(("raw", "match"), BAD_CDR, ids=["short", "xcdr2", "truncated"])
def test_decode_vector_rejects_bad_bytes(raw, match):
    with pytest.raises(MessageError, match=match):
        decode_vector(raw)

