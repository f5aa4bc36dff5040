"""The true state is what the KPIs score: /lpre/state_true when the recording has it,
else /lpre/state (older recordings, runs without sensors), and kpis.json says which
(``source.state_topic``); the events come with the arrays, so the report reads the
recording once."""

from __future__ import annotations

import numpy as np
import pytest

from kpi_signals import I_PCC, toy_scaling
from lpre_plant.evaluation import recorded_run
from lpre_plant.evaluation.events import HAND_OVER, Event, events_from_recording
from lpre_plant.evaluation.report import kpis_document, report_from_arrays, report_recording
from lpre_plant.graph import contract as itf

SCALING = toy_scaling()
TRUE_P = 1.0005  # p_CC of the engine: 0.05 % above its reference 1.0
BIAS = 1.01  # the sensor reads 1 % high


def _messages(with_true: bool):
    x_r = np.ones(17)
    yield itf.TOPIC_REFERENCE, 1.25, x_r, None
    for k in range(301):  # 1.5 s to 1.8 s every 1 ms
        t = round(1.5 + 0.001 * k, 9)
        x = np.ones(12)
        x[I_PCC] = TRUE_P
        if k % 10 == 0:
            yield itf.TOPIC_SECTIONS_CMD, t, np.ones(5), None
            status = np.zeros(len(itf.CONTROLLER_STATUS_NAMES))
            status[itf.CONTROLLER_STATUS_NAMES.index("reference_t")] = 1.25
            status[itf.CONTROLLER_STATUS_NAMES.index("phase")] = float(t >= 1.55)
            yield itf.TOPIC_CONTROLLER_STATUS, t, status, None
        measured = x.copy()
        measured[I_PCC] *= BIAS
        yield itf.TOPIC_STATE, t, measured, None
        if with_true:
            yield itf.TOPIC_STATE_TRUE, t, x, None


@pytest.fixture(scope="module")
def recordings(tmp_path_factory, write_signed):
    folder = tmp_path_factory.mktemp("state_true")
    return {with_true: write_signed(folder / f"{with_true}.mcap", _messages(with_true))
            for with_true in (True, False)}


def _scored(path):
    run = recorded_run.load_run(path, SCALING)
    report = report_from_arrays(run, SCALING)
    return run, kpis_document(report.kpis, run.source, report.events)


def test_the_true_state_is_scored_when_recorded(recordings):
    run, doc = _scored(recordings[True])
    assert doc["source"]["state_topic"] == itf.TOPIC_STATE_TRUE
    # the truth's error, not the biased measurement's (1.0105: 1.05 %)
    assert doc["static_error_pct"]["p_CC"] == pytest.approx(0.05, rel=1e-9)
    assert doc["final_mean"]["p_CC"] == pytest.approx(TRUE_P, rel=1e-12)
    np.testing.assert_array_equal(run.x[:, I_PCC], TRUE_P)


def test_without_the_true_state_the_measured_one_is_scored(recordings):
    _, doc = _scored(recordings[False])
    assert doc["source"]["state_topic"] == itf.TOPIC_STATE
    assert doc["static_error_pct"]["p_CC"] == pytest.approx((TRUE_P * BIAS - 1) * 100, rel=1e-9)


def test_the_events_come_with_the_arrays(recordings):
    run = recorded_run.load_run(recordings[True], SCALING)
    assert run.events == (Event(1.55, HAND_OVER),)
    assert list(run.events) == events_from_recording(recordings[True])


@pytest.mark.slow  # the plots: about 8 s
def test_the_report_reads_the_recording_once(recordings, tmp_path, monkeypatch):
    from lpre_plant.recording import reader

    calls = []
    read = reader.read_vectors

    def counting(*args, **kwargs):
        calls.append(args)
        return read(*args, **kwargs)

    monkeypatch.setattr(reader, "read_vectors", counting)
    report = report_recording(recordings[True], SCALING, tmp_path / "out")
    assert len(calls) == 1
    assert report.events == (Event(1.55, HAND_OVER),)
