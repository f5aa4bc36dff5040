"""CDR decoding of the two message types of the graph, without rclpy.

Plain CDR (encapsulation ``0000`` or ``0001``) of std_msgs/Float64MultiArray
(`decode_vector`) and rosgraph_msgs/Clock (`decode_clock_ns`), and the
simulation time a serialized message holds (`message_time_ns`), the time the
recorder logs it at. Bytes that do not decode raise MessageError.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from lpre_plant.errors import MessageError
from lpre_plant.recording.layout import CLOCK_TYPE, MAX_LOG_TIME_NS, NS_PER_S, VECTOR_TYPE

__all__ = ["decode_clock_ns", "decode_vector", "message_time_ns"]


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
    return sec * NS_PER_S + nanosec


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
        ns = round(float(data[0]) * NS_PER_S)
    else:
        return None
    return ns if 0 <= ns <= MAX_LOG_TIME_NS else None
