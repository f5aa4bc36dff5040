"""The per-run key that proves which node published a message (DESIGN.md "Topics": one owner
per topic).

rclpy's `MessageInfo` on these wheels carries no publisher identity, and the FastDDS wheel
has no DDS security plugins, so the bench proves ownership itself: the launcher draws a
fresh random key for each run and hands it to the graph's nodes in the environment
(`RUN_KEY_ENV`); each owner attaches a message authentication code made with that key to
what it publishes, and every subscriber and reader checks it. A process that does not hold
the key (a second graph on the same domain, a stray script) cannot make a code that checks.
"""

from __future__ import annotations

import array
import hmac
import os
import secrets
import struct
import sys
from collections.abc import Mapping
from typing import Any

import numpy as np

from lpre_plant.errors import ParameterError

__all__ = ["RUN_KEY_ENV", "RUN_KEY_BYTES", "new_run_key", "decode_run_key", "run_key_from_env",
           "MAC_PREFIX", "MAC_BYTES", "message_code", "mac_label", "parse_mac_label", "sign",
           "verify"]

#: Environment variable that carries the run's key (hex) to the nodes of one graph.
RUN_KEY_ENV = "LPRE_RUN_KEY"
#: Key length: 32 bytes, the block-size-independent strength of HMAC-SHA256 (RFC 2104 Sec. 3).
RUN_KEY_BYTES = 32


def new_run_key() -> str:
    """A fresh random key for one run, as hex (what the launcher puts in `RUN_KEY_ENV`)."""
    return secrets.token_hex(RUN_KEY_BYTES)


def decode_run_key(text: str) -> bytes | None:
    """The key written as hex in `text`; None unless it is exactly RUN_KEY_BYTES bytes."""
    try:
        key = bytes.fromhex(text)
    except ValueError:
        return None
    return key if len(key) == RUN_KEY_BYTES else None


def run_key_from_env(env: Mapping[str, str] | None = None) -> bytes | None:
    """The run's key from the environment; None where none is set (a node started alone).

    ParameterError for a value that is not 2 * RUN_KEY_BYTES hex digits: a garbled key
    would make every message look foreign, so the node refuses to start instead.
    """
    text = (os.environ if env is None else env).get(RUN_KEY_ENV, "")
    if not text:
        return None
    key = decode_run_key(text)
    if key is None:
        raise ParameterError(f"environment variable {RUN_KEY_ENV} must be "
                             f"{2 * RUN_KEY_BYTES} hex digits (got {len(text)} characters)")
    return key


# --- the message authentication code ------------------------------------------------

#: Label prefix of the extra `layout.dim` entry that carries a message's code:
#: ``"mac:OWNER:HEX"`` with size 0 and stride 0 (it describes no data).
MAC_PREFIX = "mac:"
#: Bytes of HMAC-SHA256 kept (hex: twice as many digits); 128 bits, RFC 2104 Sec. 5.
MAC_BYTES = 16


def _field(text: str) -> bytes:
    raw = text.encode("utf-8", "surrogatepass")
    return struct.pack("<I", len(raw)) + raw


#: The signed bytes before the data, per (topic, owner, label): the same few texts come
#: with every message of a topic, so they are encoded once (bounded: a flood of distinct
#: labels only stops the caching).
_PREFIXES: dict[tuple[str, str, str], bytes] = {}
_PREFIXES_MAX = 256
_LITTLE_ENDIAN = sys.byteorder == "little"


def _prefix(topic: str, owner: str, label: str) -> bytes:
    key = (topic, owner, label)
    prefix = _PREFIXES.get(key)
    if prefix is None:
        prefix = _field(topic) + _field(owner) + _field(label)
        if len(_PREFIXES) < _PREFIXES_MAX:
            _PREFIXES[key] = prefix
    return prefix


def _data_bytes(data: object) -> bytes:
    """The data as float64 little endian: a message's own array('d') as it is stored
    where the machine is little endian, anything else through numpy."""
    if _LITTLE_ENDIAN and type(data) is array.array and data.typecode == "d":
        return data.tobytes()
    return np.asarray(data, dtype="<f8").tobytes()


def message_code(key: bytes, topic: str, owner: str, label: str, data: object) -> str:
    """The code (hex) of a vector message: HMAC-SHA256 with the run's key over the topic,
    the owner's node name, the first dim's label and the data as float64 little endian,
    each text length-prefixed so no two different messages share the signed bytes."""
    signed = _prefix(topic, owner, label) + _data_bytes(data)
    return hmac.digest(key, signed, "sha256")[:MAC_BYTES].hex()


def mac_label(owner: str, code: str) -> str:
    """The label of the code's `layout.dim` entry."""
    return f"{MAC_PREFIX}{owner}:{code}"


def parse_mac_label(label: str) -> tuple[str, str] | None:
    """(owner, code) of a code's label; None for a label that is not one."""
    if not label.startswith(MAC_PREFIX):
        return None
    owner, sep, code = label[len(MAC_PREFIX):].rpartition(":")
    if not sep or not owner or len(code) != 2 * MAC_BYTES:
        return None
    return owner, code


def sign(msg: Any, topic: str, owner: str, key: bytes) -> Any:
    """Attach `owner`'s code to a packed message (one extra dim) and return it."""
    from std_msgs.msg import MultiArrayDimension

    dims = msg.layout.dim
    code = message_code(key, topic, owner, dims[0].label, msg.data)
    msg.layout.dim = [*dims, MultiArrayDimension(label=mac_label(owner, code), size=0, stride=0)]
    return msg


def verify(msg: Any, topic: str, owners: tuple[str, ...], key: bytes) -> str | None:
    """None when `msg` carries a valid code of one of `owners` made with `key`; else the
    cause: "unsigned" (no code), "foreign" (a code in another node's name) or "bad code"
    (a code that does not check: another key, or a message changed after signing)."""
    dims = msg.layout.dim
    if len(dims) != 2:
        return "unsigned"
    parsed = parse_mac_label(dims[1].label)
    if parsed is None:
        return "unsigned"
    owner, code = parsed
    if owner not in owners:
        return "foreign"
    want = message_code(key, topic, owner, dims[0].label, msg.data)
    return None if hmac.compare_digest(want, code) else "bad code"
