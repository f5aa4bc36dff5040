"""The message authentication code (no ROS): sign, verify, the hostile variants, and the
contract's unpack taking exactly the code's extra dim."""

from __future__ import annotations

import numpy as np
import pytest
from std_msgs.msg import MultiArrayDimension

from lpre_plant.errors import MessageError, ParameterError
from lpre_plant.graph import authentication as auth
from lpre_plant.graph import contract as itf

KEY = bytes(range(32))
TOPIC = itf.TOPIC_STATE
OWNERS = itf.owners_of(TOPIC)


def signed(key: bytes = KEY, owner: str = "lpre_plant", t: float = 1.5):
    msg = itf.pack(t, np.linspace(0.5, 1.5, 12), itf.STATE_NAMES)
    return auth.sign(msg, TOPIC, owner, key)


def test_a_signed_message_verifies_and_stays_a_plain_vector():
    msg = signed()
    assert auth.verify(msg, TOPIC, OWNERS, KEY) is None
    assert len(msg.layout.dim) == 2
    mac = msg.layout.dim[1]
    assert mac.label.startswith("mac:lpre_plant:") and mac.size == 0 and mac.stride == 0
    t, v = itf.unpack(msg, itf.STATE_NAMES, topic=TOPIC)
    assert t == 1.5 and np.allclose(v, np.linspace(0.5, 1.5, 12))


def test_a_flipped_data_byte_breaks_the_code():
    msg = signed()
    raw = bytearray(np.asarray(msg.data, dtype="<f8").tobytes())
    raw[17] ^= 0x01
    msg.data = np.frombuffer(bytes(raw), dtype="<f8").tolist()
    assert auth.verify(msg, TOPIC, OWNERS, KEY) == "bad code"


def test_a_flipped_code_digit_or_another_topic_or_label_breaks_it():
    msg = signed()
    label = msg.layout.dim[1].label
    msg.layout.dim[1].label = label[:-1] + ("0" if label[-1] != "0" else "1")
    assert auth.verify(msg, TOPIC, OWNERS, KEY) == "bad code"
    assert auth.verify(signed(), itf.TOPIC_OUTPUTS, OWNERS, KEY) == "bad code"
    msg = signed()
    msg.layout.dim[0].label = msg.layout.dim[0].label + "x"
    assert auth.verify(msg, TOPIC, OWNERS, KEY) == "bad code"


def test_a_wrong_owner_and_a_wrong_key_are_refused():
    assert auth.verify(signed(owner="lpre_controller"), TOPIC, OWNERS, KEY) == "foreign"
    assert auth.verify(signed(key=bytes(32)), TOPIC, OWNERS, KEY) == "bad code"
    # a forger that writes the owner's name without the key
    forged = signed(key=b"\x07" * 32, owner="lpre_plant")
    assert auth.verify(forged, TOPIC, OWNERS, KEY) == "bad code"


def test_an_unsigned_message_is_unsigned():
    msg = itf.pack(1.5, np.ones(12), itf.STATE_NAMES)
    assert auth.verify(msg, TOPIC, OWNERS, KEY) == "unsigned"


def test_unpack_takes_the_code_dim_and_nothing_else():
    msg = signed()
    msg.layout.dim[1].size = 3  # a code dim describes no data
    with pytest.raises(MessageError, match="dimension"):
        itf.unpack(msg, itf.STATE_NAMES)
    msg = itf.pack(1.5, np.ones(12), itf.STATE_NAMES)
    msg.layout.dim = [*msg.layout.dim, MultiArrayDimension(label="x", size=0, stride=0)]
    with pytest.raises(MessageError, match="dimension"):
        itf.unpack(msg, itf.STATE_NAMES)
    msg = signed()
    msg.layout.dim = [*msg.layout.dim, msg.layout.dim[1]]  # three dims
    with pytest.raises(MessageError, match="dimension"):
        itf.unpack(msg, itf.STATE_NAMES)


def test_mac_labels_parse_only_when_well_formed():
    code = "ab" * auth.MAC_BYTES
    assert auth.parse_mac_label(auth.mac_label("lpre_plant", code)) == ("lpre_plant", code)
    assert auth.parse_mac_label("mac:lpre_plant:abc") is None
    assert auth.parse_mac_label("t,a,b") is None
    assert auth.parse_mac_label("mac::" + code) is None


def test_every_topic_has_an_owner_named_as_the_nodes_are():
    assert set(itf.TOPIC_OWNERS) == {itf.TOPIC_CLOCK, *itf.VECTOR_TOPICS}
    assert itf.owners_of(itf.TOPIC_ANGLES) == ("lpre_actuator",)
    assert "lpre_throttle" in itf.owners_of(itf.TOPIC_SETPOINT)
    with pytest.raises(KeyError):
        itf.owners_of("/lpre/bogus")


def test_a_garbled_key_in_the_environment_is_refused():
    assert auth.run_key_from_env({}) is None
    assert auth.run_key_from_env({auth.RUN_KEY_ENV: "ab" * 32}) == bytes([0xAB]) * 32
    with pytest.raises(ParameterError):
        auth.run_key_from_env({auth.RUN_KEY_ENV: "zz"})
