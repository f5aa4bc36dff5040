"""The events of a run, for the plots: ignitions, the hand-over, scenario faults.

An event is a time and a label (`Event`). `events_from_series` derives them from a
recording's vectors (the reader's `read_vectors` output): each command of the start
sequence where its level on /lpre/sequence_events goes 0 -> 1 (the starter, the gas
generator's and the chamber's igniters: `contract.SEQUENCE_EVENT_NAMES`), and the
hand-over where the ``phase`` of /lpre/controller_status goes from the start sequence
to the closed loop (`contract.ControllerPhase`). A topic or field the recording lacks
gives no event; a level already 1 in the first message gives no event either (the
command came before the recording began, at an unknown time). Other events (a
scenario's fault times) come as plain ``(t, label)`` pairs and are merged with
`merge_events`. This module imports no rclpy.
"""

from __future__ import annotations

import pathlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from lpre_plant.graph.contract import (
    SEQUENCE_EVENT_NAMES,
    TOPIC_CONTROLLER_STATUS,
    TOPIC_SEQUENCE_EVENTS,
    ControllerPhase,
)

__all__ = [
    "HAND_OVER",
    "SEQUENCE_LABELS",
    "Event",
    "events_from_recording",
    "events_from_series",
    "merge_events",
]

#: The label of each start command's event, by its element name.
SEQUENCE_LABELS: Mapping[str, str] = {
    "starter": "starter fired",
    "gg_igniter": "GG igniter",
    "cc_igniter": "CC igniter",
}
#: The label of the switch from the start sequence to the closed loop.
HAND_OVER = "hand-over"
#: A level at or above this is "given" (the levels are 0.0 or 1.0).
_LEVEL = 0.5


@dataclass(frozen=True, order=True)
class Event:
    """Something that happened at simulation time ``t_s`` [s]."""

    t_s: float
    label: str

    def __post_init__(self) -> None:
        if not np.isfinite(self.t_s):
            raise ValueError(f"event {self.label!r}: time must be finite, got {self.t_s!r}")
        if not isinstance(self.label, str) or not self.label.strip():
            raise ValueError(f"event at {self.t_s} s: label must be a non-empty string, "
                             f"got {self.label!r}")


def _rises(t: np.ndarray, level: np.ndarray) -> list[float]:
    """The times of the samples where ``level`` goes from below to at or above _LEVEL."""
    on = np.asarray(level, dtype=float) >= _LEVEL
    return [float(t[i]) for i in np.flatnonzero(on[1:] & ~on[:-1]) + 1]


def _column(series: Any, name: str) -> np.ndarray | None:
    names = tuple(getattr(series, "names", ()) or ())
    if name not in names or len(series.t) == 0:
        return None
    return np.asarray(series.data, dtype=float)[:, names.index(name)]


def events_from_series(series: Mapping[str, Any]) -> list[Event]:
    """The start commands and the hand-over found in a recording's series, in time order."""
    events: list[Event] = []
    sequence = series.get(TOPIC_SEQUENCE_EVENTS)
    if sequence is not None:
        for name in SEQUENCE_EVENT_NAMES:
            level = _column(sequence, name)
            if level is not None:
                events += [Event(t, SEQUENCE_LABELS[name])
                           for t in _rises(np.asarray(sequence.t), level)]
    status = series.get(TOPIC_CONTROLLER_STATUS)
    if status is not None:
        phase = _column(status, "phase")
        if phase is not None:
            closed = (phase == ControllerPhase.CLOSED_LOOP).astype(float)
            events += [Event(t, HAND_OVER) for t in _rises(np.asarray(status.t), closed)]
    return sorted(events)


def merge_events(*groups: Iterable[Event | tuple[float, str]]) -> list[Event]:
    """Every event of ``groups`` (Events or ``(t, label)`` pairs), in time order, each once."""
    out = {item if isinstance(item, Event) else Event(float(item[0]), str(item[1]))
           for group in groups for item in group}
    return sorted(out)


def events_from_recording(path: pathlib.Path, allow_truncated: bool = False) -> list[Event]:
    """`events_from_series` of the MCAP recording at ``path``."""
    from lpre_plant.recording.reader import read_vectors

    return events_from_series(read_vectors(path, allow_truncated=allow_truncated))
