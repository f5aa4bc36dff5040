"""The events of a run (lpre_plant.evaluation.events): the start commands where their
levels rise, the hand-over where the controller's phase goes to the closed loop, from
series and from a recording, and plain (t, label) events merged in."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from lpre_plant.evaluation.events import (
    HAND_OVER,
    Event,
    events_from_recording,
    events_from_series,
    merge_events,
)
from lpre_plant.graph import contract as itf
from lpre_plant.recording.layout import msgtype_for
from lpre_plant.recording.qos import OfferedQos
from lpre_plant.recording.reader import VectorSeries
from lpre_plant.recording.writer import BagWriter
from recording_files import ns

T = np.round(np.arange(0.0, 0.2, 0.01), 9)


def _levels(**rise_at: float) -> np.ndarray:
    """Levels of (starter, gg_igniter, cc_igniter) over T, each 1 from its rise time on."""
    out = np.zeros((len(T), 3))
    for i, name in enumerate(itf.SEQUENCE_EVENT_NAMES):
        if name in rise_at:
            out[T >= rise_at[name] - 1e-12, i] = 1.0
    return out


def _status(phase: np.ndarray, names=itf.CONTROLLER_STATUS_NAMES) -> VectorSeries:
    data = np.zeros((len(T), len(names)))
    if "phase" in names:
        data[:, names.index("phase")] = phase
    return VectorSeries(itf.TOPIC_CONTROLLER_STATUS, tuple(names), T, T, data)


def _sequence(levels: np.ndarray) -> VectorSeries:
    return VectorSeries(itf.TOPIC_SEQUENCE_EVENTS, itf.SEQUENCE_EVENT_NAMES, T, T, levels)


def test_each_rise_of_a_start_command_and_the_hand_over_are_events_in_time_order():
    series = {
        itf.TOPIC_SEQUENCE_EVENTS: _sequence(_levels(starter=0.05, gg_igniter=0.03,
                                                     cc_igniter=0.12)),
        itf.TOPIC_CONTROLLER_STATUS: _status((T >= 0.15).astype(float)),
    }
    assert events_from_series(series) == [
        Event(0.03, "GG igniter"), Event(0.05, "starter fired"), Event(0.12, "CC igniter"),
        Event(0.15, HAND_OVER)]


def test_a_level_already_given_in_the_first_message_or_never_given_is_no_event():
    series = {itf.TOPIC_SEQUENCE_EVENTS: _sequence(_levels(starter=0.0)),
              itf.TOPIC_CONTROLLER_STATUS: _status(np.ones(len(T)))}
    assert events_from_series(series) == []


def test_a_recording_without_the_topics_or_the_phase_field_has_no_events():
    assert events_from_series({}) == []
    legacy = _status(np.zeros(len(T)), names=itf.CONTROLLER_STATUS_NAMES[:7])
    assert events_from_series({itf.TOPIC_CONTROLLER_STATUS: legacy}) == []


def test_a_phase_that_goes_back_and_forth_gives_each_hand_over():
    phase = ((T >= 0.05) & (T < 0.1) | (T >= 0.14)).astype(float)
    got = events_from_series({itf.TOPIC_CONTROLLER_STATUS: _status(phase)})
    assert got == [Event(0.05, HAND_OVER), Event(0.14, HAND_OVER)]


def test_merge_takes_pairs_and_events_sorts_and_keeps_each_once():
    merged = merge_events([Event(1.6, "hand-over")], [(1.8, "fault: VCH stuck"),
                                                      (0.4, "CC igniter"),
                                                      (1.6, "hand-over")])
    assert merged == [Event(0.4, "CC igniter"), Event(1.6, "hand-over"),
                      Event(1.8, "fault: VCH stuck")]


@pytest.mark.parametrize(("t", "label", "message"), [
    (math.nan, "fault", r"event 'fault': time must be finite, got nan"),
    (1.0, " ", r"event at 1.0 s: label must be a non-empty string, got ' '"),
])
def test_a_bad_event_is_refused_naming_it(t, label, message):
    with pytest.raises(ValueError, match=message):
        merge_events([(t, label)])


def test_events_come_out_of_a_recording(tmp_path):
    path = tmp_path / "run.mcap"
    levels = _levels(starter=0.02, cc_igniter=0.08)
    phase = (T >= 0.1).astype(float)
    with BagWriter(path) as writer:
        for topic in (itf.TOPIC_SEQUENCE_EVENTS, itf.TOPIC_CONTROLLER_STATUS):
            writer.add_topic(topic, msgtype_for(topic), [OfferedQos.from_spec(itf.qos_for(topic))])
        for k, t in enumerate(T):
            status = np.zeros(len(itf.CONTROLLER_STATUS_NAMES))
            status[-1] = phase[k]
            writer.write(itf.TOPIC_SEQUENCE_EVENTS, ns(t), serialize_message(
                itf.pack(t, levels[k], itf.SEQUENCE_EVENT_NAMES)))
            writer.write(itf.TOPIC_CONTROLLER_STATUS, ns(t), serialize_message(
                itf.pack(t, status, itf.CONTROLLER_STATUS_NAMES)))
    assert events_from_recording(path) == [Event(0.02, "starter fired"),
                                           Event(0.08, "CC igniter"), Event(0.1, HAND_OVER)]
