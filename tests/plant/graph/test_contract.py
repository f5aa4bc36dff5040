"""The topic contract: names and orders of DESIGN.md, QoS, pack/unpack and their errors."""

from __future__ import annotations

import array
import subprocess
import sys

import numpy as np
import pytest
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from lpre_plant.errors import MessageError
from lpre_plant.graph import contract as itf
from lpre_plant.graph.contract import pack, unpack


def test_vector_names_follow_design_order():
    assert itf.STATE_NAMES == (
        "omega_H", "omega_O", "p_CC", "p_GG", "p_LTH", "p_VGC",
        "mdot_LTH", "mdot_VCH", "mdot_VCO", "mdot_VGH", "mdot_VGO", "mdot_VGC",
    )  # fmt: skip
    assert itf.SECTION_NAMES == ("A_VCH", "A_VCO", "A_VGH", "A_VGO", "A_VGC")
    assert itf.ANGLE_NAMES == (
        "alpha_VCH", "alpha_VCO", "alpha_VGH", "alpha_VGO", "alpha_VGC",
    )  # fmt: skip
    assert itf.SETPOINT_NAMES == ("p_CC_r", "MR_PI_r", "MR_CC_r", "MR_GG_r")
    assert itf.REFERENCE_NAMES == itf.STATE_NAMES + itf.SECTION_NAMES
    assert itf.CONTROLLER_STATUS_NAMES[:4] == (
        "solve_time_ms", "status", "cost", "max_violation",
    )  # fmt: skip
    assert {"slack", "iterations", "deadline_miss"} <= set(itf.CONTROLLER_STATUS_NAMES)
    # the trailing fields, in order: the reference in force, then who commanded
    assert itf.CONTROLLER_STATUS_NAMES[-2:] == ("reference_t", "phase")
    assert itf.SEQUENCE_EVENT_NAMES == ("starter", "gg_igniter", "cc_igniter")
    assert {
        "p_CC_bar", "p_GG_bar", "MR_CC", "MR_GG", "MR_PI", "omega_H_rpm", "omega_O_rpm",
        "thrust_kN", "mdot_total_kg_s",
    } <= set(itf.OUTPUT_NAMES)  # fmt: skip


@pytest.mark.parametrize(
    ("names", "size"),
    [
        pytest.param(itf.STATE_NAMES, 12, id="state"),
        pytest.param(itf.SECTION_NAMES, 5, id="sections"),
        pytest.param(itf.ANGLE_NAMES, 5, id="angles"),
        pytest.param(itf.SETPOINT_NAMES, 4, id="setpoint"),
        pytest.param(itf.REFERENCE_NAMES, 17, id="reference"),
        pytest.param(itf.OUTPUT_NAMES, len(itf.OUTPUT_NAMES), id="outputs"),
        pytest.param(itf.CONTROLLER_STATUS_NAMES, 9, id="controller-status"),
        pytest.param(itf.SEQUENCE_EVENT_NAMES, 3, id="sequence-events"),
    ],
)
def test_vector_sizes_and_unique_names(names, size):
    assert len(names) == size
    assert len(set(names)) == size
    assert "t" not in names


def test_registry_covers_every_vector_topic_with_its_qos():
    expected = {
        "/lpre/setpoint": itf.SETPOINT_NAMES,
        "/lpre/reference": itf.REFERENCE_NAMES,
        "/lpre/state": itf.STATE_NAMES,
        "/lpre/state_true": itf.STATE_NAMES,
        "/lpre/state_sampled": itf.STATE_NAMES,
        "/lpre/sequence_events": itf.SEQUENCE_EVENT_NAMES,
        "/lpre/outputs": itf.OUTPUT_NAMES,
        "/lpre/valve_sections_cmd": itf.SECTION_NAMES,
        "/lpre/valve_angles_cmd": itf.ANGLE_NAMES,
        "/lpre/valve_angles": itf.ANGLE_NAMES,
        "/lpre/valve_angles_period": itf.period_angle_names(10),
        "/lpre/controller_status": itf.CONTROLLER_STATUS_NAMES,
    }
    assert {topic: entry.names for topic, entry in itf.VECTOR_TOPICS.items()} == expected
    for topic, entry in itf.VECTOR_TOPICS.items():
        assert entry.topic == topic
        latched = topic == itf.TOPIC_REFERENCE
        assert entry.qos.transient_local is latched
        assert entry.qos.depth == (1 if latched else 3100)
    assert itf.qos_for("/clock") == itf.CLOCK_QOS
    with pytest.raises(KeyError, match=r"unknown topic '/lpre/nope'; known topics: /clock, "):
        itf.qos_for("/lpre/nope")


def test_a_periods_angles_are_named_tick_by_tick_and_not_recorded():
    from lpre_plant.model.open_loop_run import CONTROL_PERIOD_S, PLANT_TICK_S

    assert itf.DEFAULT_PERIOD_TICKS == round(CONTROL_PERIOD_S / PLANT_TICK_S)
    names = itf.period_angle_names(2)
    assert names == ("alpha_VCH_0", "alpha_VCO_0", "alpha_VGH_0", "alpha_VGO_0",
                     "alpha_VGC_0", "alpha_VCH_1", "alpha_VCO_1", "alpha_VGH_1",
                     "alpha_VGO_1", "alpha_VGC_1")
    for bad in (0, -1, 2.0, True):
        with pytest.raises(MessageError, match="whole number of ticks"):
            itf.period_angle_names(bad)
    assert itf.owners_of(itf.TOPIC_ANGLES_PERIOD) == itf.owners_of(itf.TOPIC_ANGLES)
    # the recording holds every vector topic but the per-period copy of the angles
    recorded = itf.recorded_topics()
    assert recorded[0] == "/clock"
    assert set(recorded[1:]) == set(itf.VECTOR_TOPICS) - {itf.TOPIC_ANGLES_PERIOD}


@pytest.mark.ros
def test_qos_specs_build_rclpy_profiles():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    latched = itf.LATCHED_QOS.to_rclpy()
    data = itf.DATA_QOS.to_rclpy()

    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert latched.depth == 1
    assert data.durability == DurabilityPolicy.VOLATILE
    assert data.depth == 3100
    for profile in (latched, data):
        assert profile.reliability == ReliabilityPolicy.RELIABLE
        assert profile.history == HistoryPolicy.KEEP_LAST


def test_interfaces_imports_no_rclpy():
    code = (
        "import sys, lpre_plant.graph.contract, lpre_plant.version_cli;"
        "bad = [m for m in ('rclpy', 'casadi') if m in sys.modules];"
        "sys.exit(f'imported {bad}' if bad else 0)"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --- pack -----------------------------------------------------------------------


def test_pack_follows_layout_contract():
    values = np.linspace(0.5, 1.6, 12)
    msg = pack(1.75, values, itf.STATE_NAMES)

    assert isinstance(msg, Float64MultiArray)
    assert list(msg.data) == [1.75, *values]
    (dim,) = msg.layout.dim
    assert dim.label == "t,omega_H,omega_O,p_CC,p_GG,p_LTH,p_VGC,mdot_LTH,mdot_VCH," + (
        "mdot_VCO,mdot_VGH,mdot_VGO,mdot_VGC"
    )
    assert dim.size == dim.stride == 13
    assert msg.layout.data_offset == 0


@pytest.mark.parametrize(
    "names",
    [pytest.param(entry.names, id=entry.topic) for entry in itf.VECTOR_TOPICS.values()],
)
def test_pack_unpack_round_trip(names):
    rng = np.random.default_rng(len(names))
    values = rng.normal(size=len(names))

    t, back = unpack(pack(2.5, values, names), names)

    assert t == 2.5
    np.testing.assert_array_equal(back, values)
    assert back.dtype == np.float64


def test_unpack_returns_a_copy():
    msg = pack(0.0, [1.0, 2.0, 3.0, 4.0], itf.SETPOINT_NAMES)
    _, values = unpack(msg, itf.SETPOINT_NAMES)
    values[0] = 99.0
    assert msg.data[1] == 1.0


@pytest.mark.parametrize(
    ("t", "values", "names", "match"),
    [
        pytest.param(
            0.0, [1.0] * 11, itf.STATE_NAMES,
            r"expected a vector of 12 values \(omega_H, .*\), got shape \(11,\)",
            id="too-few-values",
        ),
        pytest.param(
            0.0, np.ones((2, 5)), itf.SECTION_NAMES,
            r"expected a vector of 5 values .*got shape \(2, 5\)",
            id="matrix",
        ),
        pytest.param(
            float("nan"), [1.0] * 4, itf.SETPOINT_NAMES,
            r"simulation time t must be finite, got nan",
            id="nan-time",
        ),
        pytest.param(
            0.0, [1.0, float("inf"), 6.0, float("nan")], itf.SETPOINT_NAMES,
            r"refusing to pack non-finite values: MR_PI_r=inf, MR_GG_r=nan",
            id="non-finite-values",
        ),
        pytest.param(
            0.0, ["a"] * 4, itf.SETPOINT_NAMES,
            r"cannot pack 5 elements \(t \+ 4 setpoint\)",
            id="not-numbers",
        ),
        pytest.param(0.0, [], (), r"names must not be empty", id="no-names"),
        pytest.param(
            0.0, [1.0, 2.0], ("a", "b,c"), r"without commas .*got 'b,c'", id="comma-in-name",
        ),
        pytest.param(
            0.0, [1.0], "p_CC", r"names must be a sequence .*got the string 'p_CC'",
            id="names-as-string",
        ),
    ],
)  # fmt: skip
def test_pack_rejects_bad_input(t, values, names, match):
    with pytest.raises(MessageError, match=match):
        pack(t, values, names)


# --- unpack errors --------------------------------------------------------------


def _message(data, label=None, size=None, stride=None, dims=1):
    msg = Float64MultiArray()
    msg.data = array.array("d", data)
    if dims:
        n = len(data)
        dim = MultiArrayDimension(
            label=label if label is not None else "",
            size=n if size is None else size,
            stride=n if stride is None else stride,
        )
        msg.layout.dim = [dim] * dims
    return msg


STATE_LABEL = itf.label_for(itf.STATE_NAMES)


@pytest.mark.parametrize(
    ("msg", "match"),
    [
        pytest.param(
            _message([0.0] * 11, STATE_LABEL),
            r"^expected 13 elements \(t \+ 12 state\) on /lpre/state, got 11$",
            id="too-short",
        ),
        pytest.param(
            _message([0.0] * 14, STATE_LABEL),
            r"^expected 13 elements \(t \+ 12 state\) on /lpre/state, got 14$",
            id="too-long",
        ),
        pytest.param(
            _message([0.0] * 13, dims=0),
            r"^missing layout on /lpre/state: layout.dim is empty, expected one dimension "
            r"labelled 't,omega_H,",
            id="missing-layout",
        ),
        pytest.param(
            _message([0.0] * 13, STATE_LABEL, dims=2),
            r"expected one layout dimension with data_offset 0 on /lpre/state, got 2 dimensions",
            id="two-dimensions",
        ),
        pytest.param(
            _message([0.0] * 13, STATE_LABEL, size=12),
            r"layout on /lpre/state says size 12, stride 13; expected both = 13",
            id="wrong-dim-size",
        ),
        pytest.param(
            _message([0.0] * 13, STATE_LABEL.replace("p_GG", "p_XX")),
            r"^wrong labels on /lpre/state: element 4 is 'p_XX', expected 'p_GG' \(expected "
            r"'t,omega_H,",
            id="wrong-label",
        ),
        pytest.param(
            _message([0.0] * 13, STATE_LABEL[2:] + ",t"),
            r"wrong labels on /lpre/state: element 0 is 'omega_H', expected 't'",
            id="t-not-first",
        ),
        pytest.param(
            _message([0.0] * 13, STATE_LABEL + ","),
            r"wrong labels on /lpre/state: 14 labels for 13 elements",
            id="trailing-comma",
        ),
        pytest.param(
            _message([0.0] * 13, ""),
            r"wrong labels on /lpre/state: element 0 is '', expected 't'",
            id="empty-label",
        ),
        pytest.param(
            _message([0.1, float("nan")] + [0.0] * 11, STATE_LABEL),
            r"^non-finite values on /lpre/state: omega_H=nan$",
            id="nan-value",
        ),
        pytest.param(
            _message([float("inf")] + [0.0] * 11 + [float("-inf")], STATE_LABEL),
            r"^non-finite values on /lpre/state: t=inf, mdot_VGC=-inf$",
            id="inf-time-and-value",
        ),
        pytest.param(
            "not a message",
            r"^expected a std_msgs/Float64MultiArray on /lpre/state, got str$",
            id="wrong-type",
        ),
    ],
)
def test_unpack_rejects_malformed_messages(msg, match):
    with pytest.raises(MessageError, match=match):
        unpack(msg, itf.STATE_NAMES, topic=itf.TOPIC_STATE)


@pytest.mark.parametrize(
    ("names", "kind"),
    [
        pytest.param(itf.SECTION_NAMES, "5 valve sections", id="sections"),
        pytest.param(itf.ANGLE_NAMES, "5 valve angles", id="angles"),
        pytest.param(itf.REFERENCE_NAMES, "17 reference", id="reference"),
        pytest.param(("a", "b"), "2 values", id="unregistered-names"),
    ],
)
def test_unpack_error_names_the_vector_kind_without_topic(names, kind):
    match = rf"^expected {len(names) + 1} elements \(t \+ {kind}\), got 1$"
    with pytest.raises(MessageError, match=match):
        unpack(_message([0.0]), names)


def test_message_error_is_a_value_error():
    with pytest.raises(ValueError):
        unpack(Float64MultiArray(), itf.SETPOINT_NAMES)
