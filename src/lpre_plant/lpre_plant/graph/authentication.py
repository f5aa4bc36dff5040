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

import os
import secrets
from collections.abc import Mapping

from lpre_plant.errors import ParameterError

__all__ = ["RUN_KEY_ENV", "RUN_KEY_BYTES", "new_run_key", "run_key_from_env"]

#: Environment variable that carries the run's key (hex) to the nodes of one graph.
RUN_KEY_ENV = "LPRE_RUN_KEY"
#: Key length: 32 bytes, the block-size-independent strength of HMAC-SHA256 (RFC 2104 Sec. 3).
RUN_KEY_BYTES = 32


def new_run_key() -> str:
    """A fresh random key for one run, as hex (what the launcher puts in `RUN_KEY_ENV`)."""
    return secrets.token_hex(RUN_KEY_BYTES)


def run_key_from_env(env: Mapping[str, str] | None = None) -> bytes | None:
    """The run's key from the environment; None where none is set (a node started alone).

    ParameterError for a value that is not 2 * RUN_KEY_BYTES hex digits: a garbled key
    would make every message look foreign, so the node refuses to start instead.
    """
    text = (os.environ if env is None else env).get(RUN_KEY_ENV, "")
    if not text:
        return None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != RUN_KEY_BYTES:
        raise ParameterError(f"environment variable {RUN_KEY_ENV} must be "
                             f"{2 * RUN_KEY_BYTES} hex digits (got {len(text)} characters)")
    return key
