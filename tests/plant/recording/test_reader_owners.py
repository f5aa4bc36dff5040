"""The readers take what the nodes would take: in a recording that holds the run's key
(the recorder's ``lpre_run`` record) a message without the owner's valid code, a
stream's stamp seen already and a stamp that goes back are skipped and counted, and the
KPIs are those of the clean file; the report scores against the reference the
controller used (its status's ``reference_t``). No ROS graph."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from lpre_plant.errors import RecordingError
from lpre_plant.evaluation.recorded_run import arrays_from_series, load_run
from lpre_plant.evaluation.report import report_from_arrays
from lpre_plant.graph import authentication as auth
from lpre_plant.graph import contract as itf
from lpre_plant.model.nlss import engine_scaling
from lpre_plant.model.parameters import build_engine
from lpre_plant.model.valves import section_max
from lpre_plant.recording.layout import msgtype_for
from lpre_plant.recording.reader import (
    LEGACY_STATUS_NAMES,
    PRE_PHASE_STATUS_NAMES,
    RUN_KEY_FIELD,
    RUN_METADATA,
    read_vectors,
    run_key,
)
from lpre_plant.recording.writer import BagWriter

KEY = bytes(range(32))
OTHER_KEY = b"\x5a" * 32
TICKS = 60
SCALING = engine_scaling(build_engine())
U = 0.5 * section_max()
REF_T = (1.25, 1.8)  # the second reference: recorded, refused by the controller
REFS = (np.concatenate([np.ones(12), U]), np.concatenate([np.full(12, 0.8), U]))


def _ns(t: float) -> int:
    return round(t * 1e9)


def _state(t: float) -> np.ndarray:
    return 1.0 + 0.2 * np.exp(-(t - 1.5) / 0.1) * np.linspace(0.5, 1.0, 12)


def _msg(topic: str, t: float, v, key: bytes | None = KEY, owner: str | None = None) -> bytes:
    msg = itf.pack(t, v, itf.VECTOR_TOPICS[topic].names)
    if key is not None:
        auth.sign(msg, topic, owner or itf.owners_of(topic)[0], key)
    return serialize_message(msg)


def _write(path, hostile: bool, key: bytes | None = KEY, status_names=None,
           status_ref: float = REF_T[0]) -> None:
    status_names = status_names or itf.CONTROLLER_STATUS_NAMES
    with BagWriter(path) as w:
        if key is not None:
            w.add_metadata(RUN_METADATA, {RUN_KEY_FIELD: key.hex()})
        for topic in (itf.TOPIC_REFERENCE, itf.TOPIC_STATE, itf.TOPIC_SECTIONS_CMD,
                      itf.TOPIC_CONTROLLER_STATUS):
            w.add_topic(topic, msgtype_for(topic))
        w.write(itf.TOPIC_REFERENCE, _ns(REF_T[0]), _msg(itf.TOPIC_REFERENCE, REF_T[0], REFS[0],
                                                         key))
        for k in range(TICKS):
            t = round(1.5 + 0.001 * k, 9)
            if k == 30:
                w.write(itf.TOPIC_REFERENCE, _ns(REF_T[1]),
                        _msg(itf.TOPIC_REFERENCE, REF_T[1], REFS[1], key))
            if hostile and k == 20:
                future = 1.5 + 0.001 * 25  # a false state for a tick not reached yet
                w.write(itf.TOPIC_STATE, _ns(future),
                        _msg(itf.TOPIC_STATE, future, np.full(12, 3.0), OTHER_KEY))
                w.write(itf.TOPIC_STATE, _ns(future),
                        _msg(itf.TOPIC_STATE, future, np.full(12, 3.0), None))
            w.write(itf.TOPIC_STATE, _ns(t), _msg(itf.TOPIC_STATE, t, _state(t), key))
            if hostile and k == 40:
                # the owner's message again, and an old one: codes check, stamps do not
                w.write(itf.TOPIC_STATE, _ns(t), _msg(itf.TOPIC_STATE, t, _state(t), key))
                w.write(itf.TOPIC_STATE, _ns(1.51), _msg(itf.TOPIC_STATE, 1.51, _state(2.0), key))
            if k % 10 == 0:
                w.write(itf.TOPIC_SECTIONS_CMD, _ns(t), _msg(itf.TOPIC_SECTIONS_CMD, t, U, key))
                status = np.zeros(len(status_names))
                if "reference_t" in status_names:
                    status[status_names.index("reference_t")] = status_ref
                msg = itf.pack(t, status, status_names)
                if key is not None:
                    auth.sign(msg, itf.TOPIC_CONTROLLER_STATUS, itf.OWNER_CONTROLLER, key)
                w.write(itf.TOPIC_CONTROLLER_STATUS, _ns(t), serialize_message(msg))


def _kpis(path) -> dict:
    run = load_run(path, SCALING)
    return report_from_arrays(run, SCALING, check_rates=False).kpis.as_dict()


def test_a_keyed_recording_keeps_only_the_owners_messages(tmp_path):
    clean, hostile = tmp_path / "clean.mcap", tmp_path / "hostile.mcap"
    _write(clean, hostile=False)
    _write(hostile, hostile=True)

    series = read_vectors(hostile)
    state = series[itf.TOPIC_STATE]
    assert dict(state.skipped) == {"bad code": 1, "unsigned": 1, "duplicate": 1, "past": 1}
    assert len(state) == TICKS and np.all(np.diff(state.t) > 0)
    np.testing.assert_array_equal(state.data, read_vectors(clean)[itf.TOPIC_STATE].data)
    assert not read_vectors(clean)[itf.TOPIC_STATE].skipped
    assert _kpis(hostile) == _kpis(clean)
    assert load_run(hostile, SCALING).source["skipped_messages"] == {
        itf.TOPIC_STATE: {"bad code": 1, "unsigned": 1, "duplicate": 1, "past": 1}}


def test_a_code_in_another_nodes_name_is_foreign(tmp_path):
    path = tmp_path / "run.mcap"
    with BagWriter(path) as w:
        w.add_metadata(RUN_METADATA, {RUN_KEY_FIELD: KEY.hex()})
        w.add_topic(itf.TOPIC_STATE, msgtype_for(itf.TOPIC_STATE))
        w.write(itf.TOPIC_STATE, _ns(1.5), _msg(itf.TOPIC_STATE, 1.5, _state(1.5), KEY,
                                                owner="lpre_controller"))
    assert dict(read_vectors(path)[itf.TOPIC_STATE].skipped) == {"foreign": 1}


def test_an_unkeyed_recording_takes_unsigned_messages_but_not_their_stamps_twice(tmp_path):
    path = tmp_path / "old.mcap"
    _write(path, hostile=True, key=None)
    state = read_vectors(path)[itf.TOPIC_STATE]
    # no key: the codes are not checked and a reader knows no tick grid, so the false
    # state for 1.525 s is taken (it came first) and the owner's 1.520 .. 1.524 s are past,
    # its 1.525 s a duplicate: why the recorder keeps the run's key
    assert dict(state.skipped) == {"duplicate": 3, "past": 6}
    assert len(state) == TICKS - 5
    assert np.all(np.diff(state.t) > 0)


@pytest.mark.parametrize("text", ["", "zz" * 32, "ab" * 31])
def test_a_damaged_run_key_is_one_error(tmp_path, text):
    assert run_key({}) is None
    with pytest.raises(RecordingError, match="no usable run key"):
        run_key({RUN_METADATA: {RUN_KEY_FIELD: text}})


def test_the_report_scores_against_the_reference_the_controller_used(tmp_path):
    path = tmp_path / "run.mcap"
    _write(path, hostile=False)  # status says REF_T[0] throughout: REF_T[1] was refused
    run = load_run(path, SCALING)
    np.testing.assert_array_equal(run.reference, REFS[0])
    assert run.source["reference_t"] == REF_T[0]
    np.testing.assert_array_equal(run.p_cc_r_history[0], [REF_T[0]])

    taken = tmp_path / "taken.mcap"
    _write(taken, hostile=False, status_ref=REF_T[1])
    np.testing.assert_array_equal(load_run(taken, SCALING).reference, REFS[1])


def test_a_status_recorded_before_the_phase_field_is_read_as_recorded(tmp_path):
    path = tmp_path / "pre_phase.mcap"
    _write(path, hostile=False, key=None, status_names=PRE_PHASE_STATUS_NAMES,
           status_ref=REF_T[1])
    status = read_vectors(path)[itf.TOPIC_CONTROLLER_STATUS]
    assert status.names == PRE_PHASE_STATUS_NAMES and len(status) == TICKS // 10
    assert not status.skipped
    np.testing.assert_array_equal(load_run(path, SCALING).reference, REFS[1])


def test_a_status_without_reference_t_keeps_the_last_reference(tmp_path):
    path = tmp_path / "legacy.mcap"
    _write(path, hostile=False, key=None, status_names=LEGACY_STATUS_NAMES)
    series = read_vectors(path)
    status = series[itf.TOPIC_CONTROLLER_STATUS]
    assert status.names == LEGACY_STATUS_NAMES and len(status) == TICKS // 10
    assert not status.skipped
    run = arrays_from_series(series, SCALING)
    np.testing.assert_array_equal(run.reference, REFS[1])  # the last one, as before
    assert "reference_t" not in run.source
