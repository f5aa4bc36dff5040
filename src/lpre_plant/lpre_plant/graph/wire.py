"""The graph's vector messages on the wire: serialized std_msgs/Float64MultiArray (plain
CDR, little endian) written and read by the nodes themselves, without rclpy's message
objects.

rclpy's publish of a message object converts it to C and serializes it; its take
deserializes and builds the Python objects (a Float64MultiArray, its two
MultiArrayDimension, the array). For the graph's vectors of 5 to 19 doubles that costs
more than the bytes: a publish with one remote subscriber took 150 us of CPU per message
against 115 us for the same bytes, a take 210 us against 140 us (2026-12-18, 3000
messages at 1 kHz, docs/benchmarks.md "Wire form"). So a node publishes the bytes
`encode_vector` writes (rclpy's `Publisher.publish` takes bytes) and subscribes raw;
`decode_vector` gives a light view (`WireVector`) with the fields `contract.unpack` and
`authentication.verify` read, and the admission checks it as it checked a message object.

rclpy reads these bytes back as the same message and its own serialization has the same
length (a test checks every topic); only the alignment padding differs, zero here, left as
found in memory by rclpy's. So the recorder, the readers and Foxglove see the same
recordings. Byte layout (offsets after the 4-byte encapsulation header; CDR aligns each
primitive to its size from there):

    u32 number of dims
    per dim: u32 length of the label + 1, label bytes, NUL, pad to 4; u32 size; u32 stride
    u32 data_offset
    u32 number of doubles, pad to 8 (Fast CDR pads even before none), the doubles

No rclpy here (importable by the readers and the tests without a ROS context).
"""

from __future__ import annotations

import array
import struct
import sys
from typing import NamedTuple

from lpre_plant.errors import MessageError

__all__ = ["CDR_LE_HEADER", "MAX_DIMS", "WireDim", "WireLayout", "WireVector", "encode_vector",
           "decode_vector", "encode_clock"]

#: Encapsulation header of plain CDR, little endian (what Fast DDS writes on x86 and ARM).
CDR_LE_HEADER = b"\x00\x01\x00\x00"
#: Dims a graph message has: the vector's, and the code's (authentication.sign). A message
#: with more is malformed for the contract; reading stops there, before any allocation.
MAX_DIMS = 2
_LITTLE_ENDIAN = sys.byteorder == "little"
_U32 = struct.Struct("<I")
_U32X2 = struct.Struct("<II")
_CLOCK = struct.Struct("<iI")


class WireDim(NamedTuple):
    """One `layout.dim` entry as the checks read it."""

    label: str
    size: int
    stride: int


class WireLayout(NamedTuple):
    dim: list[WireDim]
    data_offset: int


class WireVector(NamedTuple):
    """A decoded vector message: ``layout.dim``, ``layout.data_offset`` and ``data`` (an
    ``array('d')``), the attributes of a Float64MultiArray that the graph's checks read."""

    layout: WireLayout
    data: array.array


def _pad(offset: int, size: int) -> bytes:
    """Zero bytes that bring `offset` (counted after the header) to a multiple of `size`."""
    return b"\x00" * (-offset % size)


def _dim_bytes(offset: int, label: str, size: int) -> bytes:
    """A dim written at `offset` (after the header): its label, size and stride = size."""
    text = label.encode("utf-8") + b"\x00"
    head = _U32.pack(len(text)) + text
    return head + _pad(offset + len(head), 4) + _U32X2.pack(size, size)


#: The bytes of the header, the dim count and the vector's dim, per (label, dim count): a
#: topic's label is the same in every message, so it is written once (bounded: a flood of
#: distinct labels only stops the caching).
_FIRST_DIMS: dict[tuple[str, int, int], bytes] = {}
_FIRST_DIMS_MAX = 256


def _first_dim(label: str, size: int, n_dims: int) -> bytes:
    key = (label, size, n_dims)
    head = _FIRST_DIMS.get(key)
    if head is None:
        head = CDR_LE_HEADER + _U32.pack(n_dims) + _dim_bytes(4, label, size)
        if len(_FIRST_DIMS) < _FIRST_DIMS_MAX:
            _FIRST_DIMS[key] = head
    return head


def encode_vector(label: str, data: array.array, code_label: str | None = None) -> bytes:
    """The serialized Float64MultiArray with one dim (`label`, size = stride = len(data)),
    a second for the code when `code_label` is given (size 0), data_offset 0 and `data`
    (an ``array('d')``, the checked vector of `contract.packed_data`)."""
    n = len(data)
    out = _first_dim(label, n, 1 if code_label is None else 2)
    if code_label is not None:
        out += _dim_bytes(len(out) - 4, code_label, 0)
    out += _U32X2.pack(0, n)  # data_offset, number of doubles
    out += _pad(len(out) - 4, 8)  # even before no doubles, as Fast CDR writes it
    if not _LITTLE_ENDIAN:
        data = array.array("d", data)
        data.byteswap()
    return out + data.tobytes()


def _string(raw: bytes | bytearray | memoryview, offset: int) -> tuple[str, int]:
    """(text, offset after it and its padding) of the CDR string at `offset`."""
    if offset + 4 > len(raw):
        raise MessageError(f"Float64MultiArray: ends at byte {len(raw)} inside a label")
    (length,) = _U32.unpack_from(raw, offset)
    start, end = offset + 4, offset + 4 + length
    if length == 0 or end > len(raw) or raw[end - 1] != 0:
        raise MessageError(f"Float64MultiArray: a label of {length} bytes does not fit the "
                           f"{len(raw)} bytes of the message or lacks its NUL")
    try:
        text = bytes(raw[start:end - 1]).decode("utf-8")
    except UnicodeDecodeError as err:
        raise MessageError(f"Float64MultiArray: a label is not UTF-8 ({err})") from None
    return text, end + (-(end - 4) % 4)


def decode_vector(raw: bytes | bytearray | memoryview) -> WireVector:
    """The fields of a serialized Float64MultiArray (plain CDR, either byte order: a big
    endian one is read by `recording.cdr`). MessageError for bytes that do not hold one:
    too short, another encapsulation, a label that is not UTF-8, more than `MAX_DIMS`
    dims, lengths beyond the end."""
    if bytes(raw[:4]) != CDR_LE_HEADER:
        return _decode_other_order(raw)
    if len(raw) < 16:
        raise MessageError(f"Float64MultiArray: {len(raw)} bytes is too short")
    (n_dims,) = _U32.unpack_from(raw, 4)
    if n_dims > MAX_DIMS:
        raise MessageError(f"Float64MultiArray: {n_dims} layout dims (the contract has at "
                           f"most {MAX_DIMS})")
    offset = 8
    dims = []
    for _ in range(n_dims):
        label, offset = _string(raw, offset)
        if offset + 8 > len(raw):
            raise MessageError(f"Float64MultiArray: ends at byte {len(raw)} inside a dim")
        size, stride = _U32X2.unpack_from(raw, offset)
        offset += 8
        dims.append(WireDim(label, size, stride))
    if offset + 8 > len(raw):
        raise MessageError(f"Float64MultiArray: ends at byte {len(raw)} before its data")
    data_offset, count = _U32X2.unpack_from(raw, offset)
    offset += 8
    if count:
        offset += -(offset - 4) % 8
    end = offset + 8 * count
    if end > len(raw):
        raise MessageError(f"Float64MultiArray: {count} doubles do not fit the "
                           f"{len(raw)} bytes of the message")
    data = array.array("d")
    data.frombytes(raw[offset:end])
    if not _LITTLE_ENDIAN:
        data.byteswap()
    return WireVector(WireLayout(dims, data_offset), data)


def _decode_other_order(raw: bytes | bytearray | memoryview) -> WireVector:
    from lpre_plant.recording.cdr import decode_vector_fields  # the general CDR reader

    dims, data_offset, values = decode_vector_fields(bytes(raw))
    if len(dims) > MAX_DIMS:
        raise MessageError(f"Float64MultiArray: {len(dims)} layout dims (the contract has "
                           f"at most {MAX_DIMS})")
    return WireVector(WireLayout([WireDim(*d) for d in dims], data_offset),
                      array.array("d", values.tolist()))


def encode_clock(ns: int) -> bytes:
    """The serialized rosgraph_msgs/Clock of simulation time `ns` [ns] (>= 0)."""
    return CDR_LE_HEADER + _CLOCK.pack(ns // 1_000_000_000, ns % 1_000_000_000)
