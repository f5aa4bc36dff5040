"""The per-message fast paths (#13) give what the full checks give, and fall back to them."""

from __future__ import annotations

import hashlib
import hmac
import math
import struct

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from lpre_plant.errors import MessageError
from lpre_plant.graph import authentication as auth
from lpre_plant.graph import contract as itf
from lpre_plant.recording import cdr
from lpre_plant.recording.layout import VECTOR_TYPE

KEY = bytes(range(32))
X = np.linspace(0.5, 1.5, len(itf.STATE_NAMES))


def _signed(t: float = 1.5, x: np.ndarray = X):
    return auth.sign(itf.pack(t, x, itf.STATE_NAMES), itf.TOPIC_STATE, "lpre_plant", KEY)


def test_the_code_is_hmac_sha256_over_the_documented_bytes():
    msg = _signed()
    label = msg.layout.dim[0].label

    def field(text: str) -> bytes:
        return struct.pack("<I", len(text.encode())) + text.encode()

    signed = (field(itf.TOPIC_STATE) + field("lpre_plant") + field(label)
              + np.asarray([1.5, *X], dtype="<f8").tobytes())
    want = hmac.new(KEY, signed, hashlib.sha256).digest()[:auth.MAC_BYTES].hex()
    assert msg.layout.dim[1].label == f"mac:lpre_plant:{want}"
    # the same code from a list of floats (the numpy path) and from the message's array
    assert auth.message_code(KEY, itf.TOPIC_STATE, "lpre_plant", label, [1.5, *X]) == want
    assert auth.verify(msg, itf.TOPIC_STATE, ("lpre_plant",), KEY) is None
    msg.data[3] += 1e-12
    assert auth.verify(msg, itf.TOPIC_STATE, ("lpre_plant",), KEY) == "bad code"


def test_unpack_takes_a_signed_message_as_the_full_checks_do():
    msg = _signed(1.75)
    t, v = itf.unpack(msg, itf.STATE_NAMES, topic=itf.TOPIC_STATE)
    t_full, v_full = itf._unpack_checked(msg, itf.STATE_NAMES, itf.TOPIC_STATE)
    assert (t, v.tolist()) == (t_full, v_full.tolist()) == (1.75, X.tolist())
    v[0] = -1.0  # a fresh array: the message is untouched
    assert msg.data[1] == X[0]


@pytest.mark.parametrize("spoil", ["nan", "label", "size", "third dim"])
def test_a_spoilt_message_gets_the_full_checks_error(spoil):
    msg = _signed()
    if spoil == "nan":
        msg.data[2] = math.nan
    elif spoil == "label":
        msg.layout.dim[0].label = msg.layout.dim[0].label.replace("t,", "time,")
    elif spoil == "size":
        msg.layout.dim[0].size = 3
    else:
        msg.layout.dim = [*msg.layout.dim, msg.layout.dim[1]]
    with pytest.raises(MessageError) as fast:
        itf.unpack(msg, itf.STATE_NAMES, topic=itf.TOPIC_STATE)
    with pytest.raises(MessageError) as full:
        itf._unpack_checked(msg, itf.STATE_NAMES, itf.TOPIC_STATE)
    assert str(fast.value) == str(full.value)


def test_finite_values_whose_sum_overflows_pack_and_unpack():
    x = np.full(len(itf.STATE_NAMES), 1.7e308)
    msg = itf.pack(1.5, x, itf.STATE_NAMES)
    assert itf.unpack(msg, itf.STATE_NAMES)[1].tolist() == x.tolist()
    first = itf.STATE_NAMES[0]
    with pytest.raises(MessageError, match=f"refusing to pack non-finite values: {first}=inf"):
        itf.pack(1.5, np.where(np.arange(x.size) == 0, np.inf, x), itf.STATE_NAMES)


def test_the_recorders_stamp_reads_as_the_decoder_does_and_falls_back_on_bad_bytes():
    raw = serialize_message(_signed(2.125))
    assert cdr.message_stamp(VECTOR_TYPE, raw) == (2_125_000_000, "")
    assert float(cdr.decode_vector(raw)[1][0]) == 2.125
    assert cdr.message_stamp(VECTOR_TYPE, raw[:-8]) == (None, "undecodable")  # data cut
    assert cdr.message_stamp(VECTOR_TYPE, raw[:10]) == (None, "undecodable")
