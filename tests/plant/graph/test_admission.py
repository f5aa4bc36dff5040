"""graph.admission without ROS: the stamps expected next, the ranges, the codes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lpre_plant.graph import authentication as auth
from lpre_plant.graph import contract as itf
from lpre_plant.graph.admission import Admission, Cause, NonDecreasing, TickSequence
from lpre_plant.model.valves import VALVE_SPECS, section_max

KEY = b"\x01" * 32
ALPHA_MAX = np.array([s.alpha_max_rad for s in VALVE_SPECS])


def state(t: float, x=None, key: bytes | None = None, owner: str = "lpre_plant"):
    msg = itf.pack(t, np.ones(12) if x is None else x, itf.STATE_NAMES)
    return msg if key is None else auth.sign(msg, itf.TOPIC_STATE, owner, key)


def ticks() -> TickSequence:
    return TickSequence(1.5, 1e-3, 1.62)


def causes(adm: Admission, msgs) -> list[object]:
    return [v[0] if isinstance(v[0], Cause) else "ok" for v in map(adm.admit, msgs)]


def test_lockstep_takes_each_tick_once_in_order():
    adm = Admission(itf.TOPIC_STATE, None, ticks())
    got = causes(adm, [state(1.5), state(1.5), state(1.501), state(1.5), state(1.503),
                       state(1.5025), state(1.502)])
    assert got == ["ok", Cause.DUPLICATE, "ok", Cause.PAST, Cause.FUTURE, Cause.OFF_GRID, "ok"]
    assert adm.counts() == {"duplicate": 1, "past": 1, "future": 1, "off grid": 1}
    assert adm.taken == 3


@pytest.mark.parametrize("t", [1e10, 1e300, -1.0, 0.0, 1.7])
def test_stamps_outside_the_run_are_dropped(t):
    adm = Admission(itf.TOPIC_STATE, None, ticks())
    assert causes(adm, [state(t), state(1.5)]) == [Cause.OUT_OF_SPAN, "ok"]


def test_realtime_takes_any_stamp_in_the_span_but_not_outside():
    rule = TickSequence(1.5, 1e-3, 1.62, lockstep=False)
    adm = Admission(itf.TOPIC_STATE, None, rule)
    assert causes(adm, [state(1.51), state(1.5), state(1.5037), state(1e10)]) == [
        "ok", "ok", "ok", Cause.OUT_OF_SPAN]


def test_a_keyed_subscriber_takes_only_the_owners_code():
    adm = Admission(itf.TOPIC_STATE, KEY, ticks())
    got = causes(adm, [state(1.5), state(1.5, key=KEY, owner="lpre_controller"),
                       state(1.5, key=b"\x02" * 32), state(1.5, key=KEY), state(1.501)])
    assert got == [Cause.UNSIGNED, Cause.FOREIGN, Cause.BAD_CODE, "ok", Cause.UNSIGNED]
    # a foreign message did not move the expected stamp: the owner's next tick is taken
    assert causes(adm, [state(1.501, key=KEY)]) == ["ok"]


def test_an_unkeyed_subscriber_takes_signed_and_unsigned_alike():
    adm = Admission(itf.TOPIC_STATE, None, ticks())
    assert causes(adm, [state(1.5, key=KEY), state(1.501)]) == ["ok", "ok"]


def test_states_must_be_positive_and_finite():
    adm = Admission(itf.TOPIC_STATE, None, ticks())
    zero, huge = np.ones(12), np.ones(12)
    zero[3], huge[0] = 0.0, 1e10
    bad = state(1.5)
    bad.data[4] = math.nan
    got = causes(adm, [state(1.5, zero), state(1.5, huge), bad, state(1.5)])
    assert got == [Cause.OUT_OF_RANGE, Cause.OUT_OF_RANGE, Cause.NON_FINITE, "ok"]


def test_angles_within_the_valve_travel_and_sections_within_bounds():
    rule = TickSequence(1.5, 1e-3, 1.62, lockstep=False)
    adm = Admission(itf.TOPIC_ANGLES, None, rule)

    def angles(a):
        return itf.pack(1.5, a, itf.ANGLE_NAMES)
    over = ALPHA_MAX.copy()
    over[2] *= 1.01
    assert causes(adm, [angles(ALPHA_MAX), angles(over), angles(-0.01 * ALPHA_MAX)]) == [
        "ok", Cause.OUT_OF_RANGE, Cause.OUT_OF_RANGE]
    adm = Admission(itf.TOPIC_SECTIONS_CMD, None, rule)

    def sections(u):
        return itf.pack(1.5, u, itf.SECTION_NAMES)
    u = section_max()
    assert causes(adm, [sections(u * 1.02), sections(u * 1.5), sections(-u)]) == [
        "ok", Cause.OUT_OF_RANGE, Cause.OUT_OF_RANGE]


def test_a_periods_angles_each_within_the_travel_in_the_runs_tick_count():
    """/lpre/valve_angles_period: every tick's angles checked (the detail names the tick),
    a run with 5 ticks a period takes its own names and drops the default's 10."""
    rule = TickSequence(1.5, 0.01, 1.62)
    adm = Admission(itf.TOPIC_ANGLES_PERIOD, None, rule)
    names = itf.period_angle_names(itf.DEFAULT_PERIOD_TICKS)
    good = np.tile(0.5 * ALPHA_MAX, itf.DEFAULT_PERIOD_TICKS)
    bad = good.copy()
    bad[5 * 7 + 2] = 1.01 * ALPHA_MAX[2]  # tick 7, VGH
    verdicts = [adm.admit(itf.pack(1.5, v, names)) for v in (bad, good)]
    assert verdicts[0][0] is Cause.OUT_OF_RANGE and verdicts[0][1].startswith("tick 7: ")
    assert np.array_equal(verdicts[1][1], good)
    five = itf.period_angle_names(5)
    short = Admission(itf.TOPIC_ANGLES_PERIOD, None, TickSequence(1.5, 0.005, 1.62),
                      names=five)
    assert causes(short, [itf.pack(1.5, good, names), itf.pack(1.5, good[:25], five)]) == [
        Cause.MALFORMED, "ok"]


def test_malformed_messages_are_malformed():
    adm = Admission(itf.TOPIC_STATE, None, ticks())
    msg = state(1.5)
    msg.data = list(msg.data)[:-1]
    assert causes(adm, [msg]) == [Cause.MALFORMED]


def test_events_never_go_back_nor_far_ahead():
    now = {"t": None}
    rule = NonDecreasing(lambda: now["t"], horizon_s=1.0, t_max=3.0)
    adm = Admission(itf.TOPIC_REFERENCE, None, rule)

    def ref(t, scale=1.0):
        v = np.concatenate([np.ones(12), 0.5 * section_max()]) * scale
        return itf.pack(t, v, itf.REFERENCE_NAMES)
    assert causes(adm, [ref(0.0), ref(0.0), ref(0.0, 0.9)]) == ["ok", Cause.DUPLICATE, "ok"]
    now["t"] = 1.6
    assert causes(adm, [ref(2.7), ref(1.7), ref(1.65), ref(5.0), ref(-1.0)]) == [
        Cause.FUTURE, "ok", Cause.PAST, Cause.OUT_OF_SPAN, Cause.OUT_OF_SPAN]
