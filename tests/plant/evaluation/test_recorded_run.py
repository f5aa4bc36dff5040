"""The recording adapter (lpre_plant.evaluation.recorded_run) on series of the reader's shape.

The MCAP side (lpre_plant.recording.reader) is left to the recording tests and to the
test that scores one run both ways (tests/controller/bench/test_campaign.py); here
`arrays_from_series` is fed series objects of the read_vectors shape.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from kpi_signals import I_PCC, I_VCO, NOMINAL, toy_scaling
from lpre_plant.errors import KpiError
from lpre_plant.evaluation.recorded_run import arrays_from_series, setpoint_from_reference
from lpre_plant.graph import contract as itf
from lpre_plant.model.scaling import Scaling
from lpre_plant.model.valves import nominal_angles


@pytest.fixture(scope="module")
def scaling() -> Scaling:
    return toy_scaling()


@pytest.mark.parametrize(("p_cc_r", "mr_scale"), [(1.0, 1.0), (0.7, 1.02)],
                         ids=["nominal", "minimum-rich"])
def test_setpoint_from_reference_uses_the_x_r_flows(scaling, p_cc_r, mr_scale):
    x_r = np.ones(17)
    x_r[I_PCC], x_r[I_VCO] = p_cc_r, mr_scale
    sp = setpoint_from_reference(x_r, scaling)
    expected = (p_cc_r, (102.0 * mr_scale + 3.0) / 20.0, 6.0 * mr_scale, 1.0)
    np.testing.assert_allclose(sp, expected, rtol=1e-12)


def _series(t, data, names):
    return SimpleNamespace(t=np.asarray(t, float), data=np.asarray(data, float),
                           names=tuple(names))


def _topics(with_cmd=True, with_reference=True, angle_names=None):
    t = np.round(np.arange(1.5, 3.0 + 1e-9, 0.01), 12)
    n = len(t)
    topics = {
        itf.TOPIC_STATE: _series(t, np.ones((n, 12)), itf.STATE_NAMES),
        itf.TOPIC_ANGLES: _series(t, np.tile(nominal_angles(), (n, 1)),
                                  angle_names or itf.ANGLE_NAMES),
        itf.TOPIC_SETPOINT: _series([0.0], [[0.7, 5.25, 6.0, 1.0]], itf.SETPOINT_NAMES),
    }
    if with_cmd:
        topics[itf.TOPIC_SECTIONS_CMD] = _series(t, np.full((n, 5), 1.1), itf.SECTION_NAMES)
    if with_reference:
        topics[itf.TOPIC_REFERENCE] = _series([0.0], np.ones((1, 17)),
                                              ("t", *itf.REFERENCE_NAMES))
    return topics


def test_series_adapter_prefers_commands_and_the_reference(scaling):
    data = dict(_topics())
    ref = data[itf.TOPIC_REFERENCE]  # a leading "t" column in names and data is accepted
    data[itf.TOPIC_REFERENCE] = _series(ref.t, np.hstack([ref.t[:, None], ref.data]), ref.names)
    arrays = arrays_from_series(data, scaling)
    assert arrays.source == {"state_topic": itf.TOPIC_STATE, "u_topic": itf.TOPIC_SECTIONS_CMD,
                             "setpoint_topic": itf.TOPIC_REFERENCE}
    np.testing.assert_allclose(arrays.u, 1.1)
    np.testing.assert_allclose(arrays.setpoint, NOMINAL, rtol=1e-12)


def test_series_adapter_falls_back_to_angles_and_setpoint(scaling):
    data = _topics(with_cmd=False, with_reference=False)
    arrays = arrays_from_series(data, scaling)
    np.testing.assert_allclose(arrays.u, 1.0, rtol=1e-9)  # nominal angles give u = 1
    np.testing.assert_allclose(arrays.setpoint, (0.7, 5.25, 6.0, 1.0))
    assert arrays.reference is None


@pytest.mark.parametrize(
    ("data", "match"),
    [
        pytest.param(lambda: {}, "has no /lpre/state", id="no-state"),
        pytest.param(lambda: {k: v for k, v in _topics(with_cmd=False).items()
                              if k != "/lpre/valve_angles"}, "no valve sections",
                     id="no-sections"),
        pytest.param(lambda: {k: v for k, v in _topics(with_reference=False).items()
                              if k != "/lpre/setpoint"}, "neither /lpre/reference",
                     id="no-reference"),
        pytest.param(lambda: _topics(with_cmd=False, angle_names=("a", "b", "c", "d", "e")),
                     "/lpre/valve_angles: expected elements alpha_VCH", id="wrong-names"),
    ],
)
def test_series_adapter_rejects_incomplete_recordings(scaling, data, match):
    with pytest.raises(KpiError, match=match):
        arrays_from_series(data(), scaling)
