"""lpre_plant.recording.reader: vector topics and /clock as arrays, and the
readers' refusals."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from lpre_plant.errors import RecordingError
from lpre_plant.graph import contract as itf
from lpre_plant.recording.layout import CLOCK_TYPE, VECTOR_TYPE
from lpre_plant.recording.reader import read_clock, read_info, read_vectors
from lpre_plant.recording.writer import BagWriter
from recording_files import ns, vector_bytes, write_recording
from recording_peer import clock_message, expected_values, hostile_messages


def test_read_vectors_gives_arrays_per_topic_in_log_time_order(tmp_path):
    path = tmp_path / "run.mcap"
    with BagWriter(path) as writer:
        writer.add_topic(itf.TOPIC_STATE, VECTOR_TYPE)
        writer.add_topic(itf.TOPIC_SETPOINT, VECTOR_TYPE)  # recorded, but no message
        for t in (1.502, 1.5, 1.501):  # arrival order is not time order
            writer.write(itf.TOPIC_STATE, ns(t), vector_bytes(itf.TOPIC_STATE, t))

    # by label: with the contract's checks a stamp older than the last is skipped (past)
    series = read_vectors(path, check_contract=False)

    assert set(series) == {itf.TOPIC_STATE, itf.TOPIC_SETPOINT}
    state = series[itf.TOPIC_STATE]
    assert state.names == itf.STATE_NAMES and len(state) == 3
    np.testing.assert_array_equal(state.t, [1.5, 1.501, 1.502])
    np.testing.assert_allclose(state.t_log, state.t, rtol=0, atol=1e-12)
    assert state.data.shape == (3, 12)
    p_cc = itf.STATE_NAMES.index("p_CC")
    np.testing.assert_array_equal(
        state.column("p_CC"), [expected_values(itf.TOPIC_STATE, t)[p_cc] for t in state.t]
    )
    np.testing.assert_array_equal(state.data[1], expected_values(itf.TOPIC_STATE, 1.501))
    setpoint = series[itf.TOPIC_SETPOINT]
    assert setpoint.names == itf.SETPOINT_NAMES and setpoint.data.shape == (0, 4)
    with pytest.raises(KeyError, match="has no element 'p_XX'"):
        state.column("p_XX")


def test_read_clock(tmp_path):
    clock = read_clock(write_recording(tmp_path / "run.mcap", ticks=5))

    np.testing.assert_allclose(clock.t, 1.5 + 0.01 * np.arange(5), atol=1e-12)
    np.testing.assert_array_equal(clock.t_log, clock.t)


def test_read_vectors_refuses_missing_wrong_and_mislabelled_topics(tmp_path):
    path = write_recording(tmp_path / "run.mcap", ticks=3)
    with pytest.raises(RecordingError, match="has no topic /lpre/valve_angles; it holds"):
        read_vectors(path, [itf.TOPIC_STATE, itf.TOPIC_ANGLES])
    with pytest.raises(RecordingError, match="not std_msgs/msg/Float64MultiArray topics"):
        read_vectors(path, [itf.TOPIC_CLOCK])

    odd = tmp_path / "odd.mcap"
    with BagWriter(odd) as writer:
        writer.add_topic(itf.TOPIC_ANGLES, VECTOR_TYPE)
        # valve sections on the angle topic: labels A_... instead of alpha_...
        writer.write(itf.TOPIC_ANGLES, ns(1.5), vector_bytes(itf.TOPIC_SECTIONS_CMD, 1.5))
    angles = read_vectors(odd)[itf.TOPIC_ANGLES]  # the nodes drop it: skipped, counted
    assert len(angles) == 0 and dict(angles.skipped) == {"refused": 1}
    assert "wrong labels on /lpre/valve_angles" in angles.first_skipped
    loose = read_vectors(odd, check_contract=False)[itf.TOPIC_ANGLES]
    assert loose.names == itf.SECTION_NAMES and len(loose) == 1


def test_a_recorded_period_of_angles_is_read_with_its_runs_tick_count(tmp_path):
    """/lpre/valve_angles_period is not recorded by default; recorded on request, a run
    with 5 ticks a period (2 ms) reads back with its own names and the contract's checks,
    and a message with another count among them is refused."""
    five = itf.period_angle_names(5)
    alpha = np.tile(0.3 * np.ones(5), 5)
    path = tmp_path / "period.mcap"
    with BagWriter(path) as writer:
        writer.add_topic(itf.TOPIC_ANGLES_PERIOD, VECTOR_TYPE)
        for k in range(3):
            t = 1.5 + 0.01 * k
            writer.write(itf.TOPIC_ANGLES_PERIOD, ns(t),
                         serialize_message(itf.pack(t, alpha, five)))
        writer.write(itf.TOPIC_ANGLES_PERIOD, ns(1.53), serialize_message(
            itf.pack(1.53, np.tile(alpha[:5], 10), itf.period_angle_names(10))))
    period = read_vectors(path)[itf.TOPIC_ANGLES_PERIOD]
    assert period.names == five and period.data.shape == (3, 25)
    assert dict(period.skipped) == {"refused": 1}


def test_not_an_mcap_file_is_a_clear_error(tmp_path):
    path = tmp_path / "notes.mcap"
    path.write_text("not a recording")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_info(path)



HOSTILE = hostile_messages(1.6)
HOSTILE_CAUSES = {"1e300": "stamp out of span", "1e10": "stamp out of span",
                  "negative": "stamp out of span", "not-utf8": "undecodable",
                  "garbage": "undecodable"}


def test_read_vectors_skips_and_counts_what_the_nodes_drop(tmp_path):
    path = tmp_path / "hostile.mcap"
    clean = [1.5 + 0.01 * k for k in range(len(HOSTILE) + 1)]
    with BagWriter(path) as writer:
        writer.add_topic(itf.TOPIC_STATE, VECTOR_TYPE)
        for k, t in enumerate(clean):
            writer.write(itf.TOPIC_STATE, ns(t), vector_bytes(itf.TOPIC_STATE, t))
            if k < len(HOSTILE):
                writer.write(itf.TOPIC_STATE, ns(t), list(HOSTILE.values())[k])
        writer.write(itf.TOPIC_STATE, 2**63 + 5, vector_bytes(itf.TOPIC_STATE, 1.7))

    state = read_vectors(path)[itf.TOPIC_STATE]

    np.testing.assert_array_equal(state.t, clean)  # every clean message, nothing else
    np.testing.assert_array_equal(state.data[3], expected_values(itf.TOPIC_STATE, clean[3]))
    expected: dict[str, int] = {"log time out of span": 1}
    for name in HOSTILE:
        cause = HOSTILE_CAUSES.get(name, "refused")
        expected[cause] = expected.get(cause, 0) + 1
    assert dict(state.skipped) == expected


def test_read_clock_skips_clocks_out_of_span(tmp_path):
    path = tmp_path / "clock.mcap"
    with BagWriter(path) as writer:
        writer.add_topic(itf.TOPIC_CLOCK, CLOCK_TYPE)
        writer.write(itf.TOPIC_CLOCK, ns(1.5), serialize_message(clock_message(1.5)))
        writer.write(itf.TOPIC_CLOCK, ns(1.5), serialize_message(clock_message(2e9)))
        writer.write(itf.TOPIC_CLOCK, ns(1.5), b"\x00\x01")

    clock = read_clock(path)

    assert clock.t.tolist() == [1.5] and clock.skipped == 2
