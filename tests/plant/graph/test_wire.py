"""The wire form (graph.wire): the bytes rclpy would write, read back as the checks need,
and bytes that hold no message refused with MessageError, never another exception."""

from __future__ import annotations

import array
import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from lpre_plant.errors import MessageError
from lpre_plant.graph import authentication as auth
from lpre_plant.graph import contract as itf
from lpre_plant.graph import wire
from lpre_plant.graph.admission import Admission, Cause, TickSequence

KEY = bytes(range(32))


def _values(topic: str, seed: int) -> np.ndarray:
    n = len(itf.VECTOR_TOPICS[topic].names)
    return np.random.default_rng(seed).uniform(0.01, 0.3, n)


def _same_message(raw: bytes, msg: Float64MultiArray) -> bool:
    """rclpy reads `raw` as `msg`, and `raw` is as long as rclpy's bytes of it (the bytes
    themselves differ in the alignment padding: ours are zero, rclpy leaves them as it
    finds them in memory)."""
    back = deserialize_message(raw, Float64MultiArray)
    return (len(raw) == len(serialize_message(msg))
            and [(d.label, d.size, d.stride) for d in back.layout.dim]
            == [(d.label, d.size, d.stride) for d in msg.layout.dim]
            and back.layout.data_offset == msg.layout.data_offset
            and back.data.tobytes() == array.array("d", msg.data).tobytes())


def _encoded(topic: str, owner: str, t: float, values, key: bytes | None = KEY) -> bytes:
    label, data = itf.packed_data(t, values, itf.VECTOR_TOPICS[topic].names)
    code = None if key is None else auth.mac_label(
        owner, auth.message_code(key, topic, owner, label, data))
    return wire.encode_vector(label, data, code)


@pytest.mark.parametrize("topic", sorted(itf.VECTOR_TOPICS))
@pytest.mark.parametrize("signed", [True, False])
def test_rclpy_reads_the_bytes_as_the_message_for_every_topic(topic, signed):
    """What a node sends is the signed message object's serialization: the recorder,
    the readers and Foxglove see the same recordings."""
    owner = itf.owners_of(topic)[0]
    for seed, t in enumerate([0.0, 1.5, 2.999, 8.6]):
        values = _values(topic, seed)
        msg = itf.pack(t, values, itf.VECTOR_TOPICS[topic].names)
        if signed:
            auth.sign(msg, topic, owner, KEY)
        assert _same_message(_encoded(topic, owner, t, values, KEY if signed else None), msg)


@pytest.mark.parametrize("label", ["", "a", "ab", "abc", "abcd", "abcde", "é,ü"])
@pytest.mark.parametrize("n", [0, 1, 2, 3])
def test_padding_of_every_label_length_and_data_size(label, n):
    """Labels of each length mod 4 and data of odd and even counts: the alignments."""
    data = array.array("d", [float(i) + 0.25 for i in range(n)])
    for code in (None, "mac:x:" + "0f" * 16, "m"):
        msg = Float64MultiArray()
        dims = [MultiArrayDimension(label=label, size=n, stride=n)]
        if code is not None:
            dims.append(MultiArrayDimension(label=code, size=0, stride=0))
        msg.layout.dim = dims
        msg.data = data
        assert _same_message(wire.encode_vector(label, data, code), msg)
        got = wire.decode_vector(serialize_message(msg))  # rclpy's bytes read back
        assert [tuple(d) for d in got.layout.dim] == [(d.label, d.size, d.stride) for d in dims]
        assert got.layout.data_offset == 0
        assert got.data.tolist() == data.tolist()


def test_decode_gives_what_unpack_and_verify_read():
    topic, owner = itf.TOPIC_STATE, "lpre_plant"
    x = _values(topic, 3)
    got = wire.decode_vector(_encoded(topic, owner, 1.25, x))
    assert type(got.data) is array.array and got.data.typecode == "d"
    t, v = itf.unpack(got, itf.STATE_NAMES, topic=topic)
    assert t == 1.25 and v.tolist() == x.tolist()
    assert auth.verify(got, topic, (owner,), KEY) is None
    assert auth.verify(got, topic, ("lpre_controller",), KEY) == "foreign"
    assert auth.verify(got, topic, (owner,), bytes(32)) == "bad code"


def test_a_big_endian_message_reads_the_same():
    """Plain CDR in the other byte order (encapsulation 0000), written by hand."""
    label, data = "t,a", [0.5, 2.0]
    text = label.encode() + b"\x00"
    body = struct.pack(">I", 1) + struct.pack(">I", len(text)) + text
    body += b"\x00" * (-len(body) % 4) + struct.pack(">II", 2, 2)
    body += struct.pack(">II", 0, 2)
    body += b"\x00" * (-len(body) % 8) + struct.pack(">2d", *data)
    got = wire.decode_vector(b"\x00\x00\x00\x00" + body)
    assert [tuple(d) for d in got.layout.dim] == [(label, 2, 2)]
    assert got.data.tolist() == data


def test_truncated_bytes_are_refused_at_every_length():
    raw = _encoded(itf.TOPIC_ANGLES, "lpre_actuator", 0.5, _values(itf.TOPIC_ANGLES, 1))
    for n in range(len(raw)):
        with pytest.raises(MessageError):
            wire.decode_vector(raw[:n])
    wire.decode_vector(raw)


@pytest.mark.parametrize("spoil", ["three dims", "huge count", "huge label", "no nul",
                                   "not utf-8", "xcdr2 header"])
def test_bytes_that_hold_no_contract_message_are_refused(spoil):
    raw = bytearray(_encoded(itf.TOPIC_ANGLES, "lpre_actuator", 0.5,
                             _values(itf.TOPIC_ANGLES, 2)))
    label_len = struct.unpack_from("<I", raw, 8)[0]
    if spoil == "three dims":
        struct.pack_into("<I", raw, 4, 3)
    elif spoil == "huge count":
        struct.pack_into("<I", raw, len(raw) - 8 * 6 - 4 - 4, 2**31)  # the doubles' count
    elif spoil == "huge label":
        struct.pack_into("<I", raw, 8, 2**31)
    elif spoil == "no nul":
        raw[12 + label_len - 1] = ord("x")
    elif spoil == "not utf-8":
        raw[12] = 0xFF
    else:
        raw[1] = 0x07  # XCDR2, not plain CDR
    with pytest.raises(MessageError):
        wire.decode_vector(bytes(raw))


def test_the_admission_takes_bytes_as_it_takes_message_objects():
    topic, owner = itf.TOPIC_ANGLES, "lpre_actuator"
    cases = []
    for k in range(3):
        values = _values(topic, k)
        cases.append(_encoded(topic, owner, 0.001 * k, values))  # the owner's
    cases.append(_encoded(topic, "lpre_plant", 0.003, _values(topic, 4)))  # foreign
    cases.append(_encoded(topic, owner, 0.003, _values(topic, 5), key=None))  # unsigned
    cases.append(_encoded(topic, owner, 0.003, _values(topic, 6), key=bytes(32)))  # bad
    cases.append(_encoded(topic, owner, 0.001, _values(topic, 7)))  # past
    cases.append(b"\x00\x01\x00\x00garbage")  # not a message
    by_bytes = Admission(topic, KEY, TickSequence(0.0, 0.001, 3.0))
    by_object = Admission(topic, KEY, TickSequence(0.0, 0.001, 3.0))
    from lpre_plant.recording.cdr import decode_vector_message

    for raw in cases:
        a = by_bytes.admit(raw)
        try:
            msg = decode_vector_message(raw)
        except MessageError:
            assert a[0] is Cause.MALFORMED
            continue
        b = by_object.admit(msg)
        assert a[0] == b[0] and (isinstance(a[0], Cause) or a[1].tolist() == b[1].tolist())
    assert by_bytes.taken == 3
    assert by_bytes.counts() == {"foreign": 1, "unsigned": 1, "bad code": 1, "past": 1,
                                 "malformed": 1}


def test_clock_bytes_are_rclpys():
    for ns in (0, 1, 999_999_999, 1_000_000_000, 2_999_000_000, 8_600_000_001):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
        assert wire.encode_clock(ns) == serialize_message(msg)
