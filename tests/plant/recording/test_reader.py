"""lpre_plant.recording.reader: vector topics and /clock as arrays, and the
readers' refusals."""

from __future__ import annotations

import numpy as np
import pytest

from lpre_plant.errors import RecordingError
from lpre_plant.graph import contract as itf
from lpre_plant.recording.layout import VECTOR_TYPE
from lpre_plant.recording.reader import read_clock, read_info, read_vectors
from lpre_plant.recording.writer import BagWriter
from recording_files import ns, vector_bytes, write_recording
from recording_peer import expected_values


def test_read_vectors_gives_arrays_per_topic_in_log_time_order(tmp_path):
    path = tmp_path / "run.mcap"
    with BagWriter(path) as writer:
        writer.add_topic(itf.TOPIC_STATE, VECTOR_TYPE)
        writer.add_topic(itf.TOPIC_SETPOINT, VECTOR_TYPE)  # recorded, but no message
        for t in (1.502, 1.5, 1.501):  # arrival order is not time order
            writer.write(itf.TOPIC_STATE, ns(t), vector_bytes(itf.TOPIC_STATE, t))

    series = read_vectors(path)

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
    with pytest.raises(RecordingError, match="differ from the contract"):
        read_vectors(odd)
    assert read_vectors(odd, check_contract=False)[itf.TOPIC_ANGLES].names == itf.SECTION_NAMES


def test_not_an_mcap_file_is_a_clear_error(tmp_path):
    path = tmp_path / "notes.mcap"
    path.write_text("not a recording")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_info(path)

