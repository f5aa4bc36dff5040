"""CDR decoding of the two message types of the graph, without rclpy.

Plain CDR (encapsulation ``0000`` or ``0001``) of std_msgs/Float64MultiArray
(`decode_vector`, and `decode_vector_message` for the contract's `unpack`) and
rosgraph_msgs/Clock (`decode_clock_ns`), and the simulation time a serialized
message holds (`message_stamp`, `message_time_ns`), the time the recorder logs
it at. Bytes that do not decode raise MessageError (a label that is not UTF-8
too); `message_stamp` never raises: it names why a message has no usable stamp.
Every length read from the bytes is checked against their size before use.
"""

from __future__ import annotations

import math
import struct

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from lpre_plant.errors import MessageError
from lpre_plant.recording.layout import (
    CLOCK_TYPE,
    MAX_PLAUSIBLE_TIME_NS,
    MAX_PLAUSIBLE_TIME_S,
    NS_PER_S,
    VECTOR_TYPE,
)

__all__ = [
    "STAMP_CAUSES",
    "decode_clock_ns",
    "decode_vector",
    "decode_vector_fields",
    "decode_vector_message",
    "message_stamp",
    "message_time_ns",
    "plausible_ns",
]

#: Why a message has no usable stamp (`message_stamp`): its bytes do not decode, it holds
#: no time (an empty vector, another type), its time is NaN or infinite, or its time is
#: outside 0 <= t <= `MAX_PLAUSIBLE_TIME_S`.
STAMP_CAUSES = ("undecodable", "no time", "non-finite", "out of span")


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
        text = text[:-1] if text.endswith(b"\x00") else text
        try:
            return text.decode("utf-8")
        except UnicodeDecodeError as err:
            raise MessageError(f"{self.what}: a label is not UTF-8 ({err.reason})") from None

    def skip_string(self) -> None:
        self.take(self.uint32())

    def float64s(self) -> np.ndarray:
        count = self.uint32()
        if count:
            self.align(8)
        start = self.take(8 * count)
        return np.frombuffer(self.raw, dtype=self.order + "f8", count=count, offset=start)


def _vector_fields(
    raw: bytes | memoryview, labels: bool
) -> tuple[list[tuple[str, int, int]], int, np.ndarray]:
    """(dims as (label, size, stride), data_offset, data) of a Float64MultiArray.

    Without ``labels`` the labels are skipped (``""``), so a label that is not
    UTF-8 does not stop the reading of the data.
    """
    cursor = _CdrCursor(raw, "Float64MultiArray")
    dims = []
    for _ in range(cursor.uint32()):  # each dimension takes >= 12 bytes: bounded by the size
        label = cursor.string() if labels else ""
        if not labels:
            cursor.skip_string()
        dims.append((label, cursor.uint32(), cursor.uint32()))
    data_offset = cursor.uint32()
    data = cursor.float64s().astype(np.float64, copy=True)
    return dims, data_offset, data


def decode_vector_fields(
    raw: bytes | memoryview,
) -> tuple[list[tuple[str, int, int]], int, np.ndarray]:
    """(dims as (label, size, stride), data_offset, data) of a serialized
    Float64MultiArray in either byte order; MessageError as `decode_vector`."""
    return _vector_fields(raw, labels=True)


def decode_vector(raw: bytes | memoryview) -> tuple[str, np.ndarray]:
    """``(label of dim[0], data)`` of a serialized std_msgs/Float64MultiArray.

    ``data`` is a fresh float64 array (``data[0]`` is the simulation time by
    the contract). The label is ``""`` for a message without layout. Raises
    MessageError for a message too short, not plain CDR or with a label that
    is not UTF-8.
    """
    dims, _, data = _vector_fields(raw, labels=True)
    return (dims[0][0] if dims else ""), data


def decode_vector_message(raw: bytes | memoryview) -> Float64MultiArray:
    """The std_msgs/Float64MultiArray a serialized one holds, layout and all (no rclpy).

    What a node's subscription would hand to `lpre_plant.graph.contract.unpack`,
    so the readers apply the nodes' own checks. MessageError as `decode_vector`.
    """
    dims, data_offset, data = _vector_fields(raw, labels=True)
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=label, size=size, stride=stride) for label, size, stride in dims
    ]
    msg.layout.data_offset = data_offset
    msg.data = data
    return msg


def decode_clock_ns(raw: bytes | memoryview) -> int:
    """The time of a serialized rosgraph_msgs/Clock [ns]."""
    cursor = _CdrCursor(raw, "Clock")
    sec = cursor.int32()
    nanosec = cursor.uint32()
    return sec * NS_PER_S + nanosec


def plausible_ns(t_s: float) -> int | None:
    """``t_s`` [s] in ns if it is finite and within the plausible span, else None."""
    if not math.isfinite(t_s) or not 0.0 <= t_s <= MAX_PLAUSIBLE_TIME_S:
        return None
    return min(round(t_s * NS_PER_S), MAX_PLAUSIBLE_TIME_NS)


_LE_U32 = struct.Struct("<I").unpack_from
_LE_F64 = struct.Struct("<d").unpack_from


def _vector_time_le(raw: bytes | memoryview) -> float | None:
    """``data[0]`` of a little-endian plain-CDR Float64MultiArray, read by offsets (the
    recorder's path: every message of a run); None for anything else (another byte
    order, an empty vector, bytes that would not decode), which `_vector_fields` reads
    and judges. Bounded like it: the data's whole extent must be in the bytes."""
    size = len(raw)
    if size < 12 or raw[0] != 0 or raw[1] != 1:
        return None
    count = _LE_U32(raw, 4)[0]
    pos = 8
    for _ in range(count):
        if pos + 4 > size:
            return None
        pos += 4 + _LE_U32(raw, pos)[0]  # the label, length-prefixed
        pos += -(pos - 4) % 4
        pos += 8  # size, stride
    pos += 4  # data_offset
    if pos + 4 > size:
        return None
    n = _LE_U32(raw, pos)[0]
    pos += 4
    pos += -(pos - 4) % 8
    if n == 0 or pos + 8 * n > size:
        return None
    return _LE_F64(raw, pos)[0]


def message_stamp(msgtype: str, raw: bytes | memoryview) -> tuple[int | None, str]:
    """``(stamp [ns], "")`` of a serialized message, or ``(None, cause)`` (`STAMP_CAUSES`).

    The stamp is ``data[0]`` of a vector (read even when a label is not
    UTF-8), the value of a Clock; it is usable when finite and within
    0 <= t <= `MAX_PLAUSIBLE_TIME_S`, so it always fits an int64 of ns.
    Never raises.
    """
    try:
        if msgtype == CLOCK_TYPE:
            ns = decode_clock_ns(raw)
            return (ns, "") if 0 <= ns <= MAX_PLAUSIBLE_TIME_NS else (None, "out of span")
        if msgtype != VECTOR_TYPE:
            return None, "no time"
        fast = _vector_time_le(raw)
        if fast is None:
            _, _, data = _vector_fields(raw, labels=False)
    except (MessageError, struct.error, ValueError, OverflowError):
        return None, "undecodable"
    if fast is not None:
        t_s = fast
    elif data.size == 0:
        return None, "no time"
    else:
        t_s = float(data[0])
    if not math.isfinite(t_s):
        return None, "non-finite"
    stamp = plausible_ns(t_s)
    return (stamp, "") if stamp is not None else (None, "out of span")


def message_time_ns(msgtype: str, raw: bytes | memoryview) -> int | None:
    """The simulation time a serialized message holds [ns], or None if it holds none.

    ``data[0]`` of a vector, the clock value of a Clock. None for another
    type, an empty vector, a non-finite time or one outside the plausible
    span (`message_stamp`); MessageError for bytes that do not decode.
    """
    ns, cause = message_stamp(msgtype, raw)
    if cause == "undecodable":
        if msgtype == CLOCK_TYPE:
            decode_clock_ns(raw)
        else:
            _vector_fields(raw, labels=False)
        raise MessageError(f"{msgtype}: the message does not decode")  # not reached
    return ns
