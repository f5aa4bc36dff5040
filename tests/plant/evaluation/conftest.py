"""Fixtures of the evaluation tests: `write_signed` writes a keyed recording, as the
recorder of a keyed graph would, with the bench's own writer and every message signed
by its topic's owner (so the reader takes them as the owner's)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from lpre_plant.graph import authentication as auth
from lpre_plant.graph import contract as itf
from lpre_plant.recording.layout import msgtype_for
from lpre_plant.recording.qos import OfferedQos
from lpre_plant.recording.reader import RUN_KEY_FIELD, RUN_METADATA
from lpre_plant.recording.writer import BagWriter

#: The run key of the recordings the fixture writes.
KEY = bytes(range(32))

#: (topic, t [s], values, element names or None for the contract's) in write order.
Message = tuple[str, float, Sequence[float] | np.ndarray, Sequence[str] | None]


def _write(path: Path, messages: Iterable[Message]) -> Path:
    messages = list(messages)
    with BagWriter(path) as writer:
        writer.add_metadata(RUN_METADATA, {RUN_KEY_FIELD: KEY.hex()})
        for topic in dict.fromkeys(m[0] for m in messages):
            writer.add_topic(topic, msgtype_for(topic), [OfferedQos.from_spec(itf.qos_for(topic))])
        for topic, t, values, names in messages:
            msg = itf.pack(t, np.asarray(values, dtype=float),
                           tuple(names) if names is not None else itf.VECTOR_TOPICS[topic].names)
            auth.sign(msg, topic, itf.owners_of(topic)[0], KEY)
            writer.write(topic, round(t * 1e9), serialize_message(msg))
    return path


@pytest.fixture(scope="session")
def write_signed() -> Callable[[Path, Iterable[Message]], Path]:
    """write(path, messages) -> path: a keyed recording of the messages, each signed."""
    return _write
