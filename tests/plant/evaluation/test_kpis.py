"""KPIs (lpre_plant.evaluation.kpis.compute_kpis) on known signals.

The synthetic runs (tests/helpers/kpi_signals.py) use a hand-made Scaling whose
nominal flows give exactly the nominal mixture ratios (MR_CC = 6, MR_GG = 1,
MR_PI = 5.25), so a state of ones is on the setpoint and each test perturbs
one column with a known effect.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from kpi_signals import DT, I_PCC, I_VCO, I_VGH, I_VGO, I_WH, NOMINAL, toy_scaling
from kpi_signals import on_setpoint_run as run
from lpre_plant.errors import KpiError
from lpre_plant.evaluation.kpis import STATIC_ERROR_KEYS, KpiWindow, compute_kpis
from lpre_plant.model.scaling import Scaling


@pytest.fixture(scope="module")
def scaling() -> Scaling:
    return toy_scaling()


# --- settling time ---------------------------------------------------------------


@pytest.mark.parametrize("p_ref", [0.7, 1.0, 1.2], ids=["minimum", "nominal", "maximum"])
@pytest.mark.parametrize("tau", [0.1, 0.2], ids=["tau100ms", "tau200ms"])
def test_first_order_rise_settles_when_the_error_reaches_one_percent(scaling, p_ref, tau):
    # p_CC = p_ref (1 - 0.3 exp(-(t - 1.5)/tau)): |error| = 1 % at 1.5 + tau ln 30
    t, x, u = run()
    x[:, I_PCC] = p_ref * (1.0 - 0.3 * np.exp(-(t - 1.5) / tau))
    k = compute_kpis(t, x, u, scaling, (p_ref, 5.25, 6.0, 1.0))
    assert k.settled
    assert k.settling_time_s == pytest.approx(1.5 + tau * math.log(30.0), abs=1e-5)
    assert k.overshoot_pct == 0.0


def test_signal_inside_the_band_from_the_start_settles_at_the_window_start(scaling):
    t, x, u = run(t0=1.0)
    x[:, I_PCC] = 1.005
    k = compute_kpis(t, x, u, scaling, NOMINAL)
    assert k.settling_time_s == pytest.approx(1.5)
    assert k.t_first_s == pytest.approx(1.5)


@pytest.mark.parametrize(
    "p_cc",
    [
        pytest.param(lambda t: 1.0 + 0.02 * np.sin(40.0 * t), id="oscillates-2pct"),
        pytest.param(lambda t: 1.0 + 0.015 + 0.0 * t, id="offset-1.5pct"),
        pytest.param(lambda t: np.where(t > 2.99, 1.02, 1.0), id="leaves-band-at-end"),
    ],
)
def test_never_settling_is_flagged_with_none(scaling, p_cc):
    t, x, u = run()
    x[:, I_PCC] = p_cc(t)
    k = compute_kpis(t, x, u, scaling, NOMINAL)
    assert k.settling_time_s is None
    assert not k.settled
    d = k.as_dict()
    assert d["settling_time_s"] is None and d["settled"] is False
    json.dumps(d, allow_nan=False)


def test_offset_settles_relative_to_its_final_value_only(scaling):
    # the paper's minimum OL case: 2.8 % static error yet a settling time
    t, x, u = run()
    x[:, I_PCC] = 1.03 * (1.0 - 0.3 * np.exp(-(t - 1.5) / 0.1))
    k = compute_kpis(t, x, u, scaling, NOMINAL)
    assert k.settling_time_s is None
    assert k.settling_time_final_value_s == pytest.approx(1.5 + 0.1 * math.log(30.0), abs=1e-4)


# --- overshoot -------------------------------------------------------------------


def _underdamped(t, zeta=0.5, wn=20.0):
    """Unit step response of a 2nd-order system starting at t = 1.5 s."""
    s = t - 1.5
    wd = wn * math.sqrt(1.0 - zeta**2)
    phi = math.acos(zeta)
    return 1.0 - np.exp(-zeta * wn * s) / math.sqrt(1.0 - zeta**2) * np.sin(wd * s + phi)


@pytest.mark.parametrize(
    ("p_cc", "p_ref", "expected_pct"),
    [
        pytest.param(lambda t: 1.0 - 0.2 * np.exp(-(t - 1.5) / 0.1), 1.0, 0.0, id="never-above"),
        pytest.param(lambda t: np.where((t > 1.6) & (t < 1.7), 1.05, 1.0), 1.0, 5.0,
                     id="bump-5pct"),
        pytest.param(lambda t: 0.7 * np.where((t > 1.6) & (t < 1.7), 1.151, 1.0), 0.7, 15.1,
                     id="minimum-point-15.1pct"),
        pytest.param(_underdamped, 1.0, 100.0 * math.exp(-math.pi * 0.5 / math.sqrt(0.75)),
                     id="second-order-zeta0.5"),
        pytest.param(lambda t: np.where(t < 1.5, 1.4, 1.0), 1.0, 0.0,
                     id="peak-before-window-ignored"),
    ],
)
def test_overshoot_is_the_peak_excess_over_the_reference(scaling, p_cc, p_ref, expected_pct):
    t, x, u = run(t0=1.0, dt=1e-4)
    x[:, I_PCC] = p_cc(t)
    k = compute_kpis(t, x, u, scaling, (p_ref, 5.25, 6.0, 1.0))
    assert k.overshoot_pct == pytest.approx(expected_pct, abs=1e-4)


# --- static errors ---------------------------------------------------------------


def test_constant_offsets_give_known_static_errors(scaling):
    t, x, u = run()
    x[:, I_PCC] = 1.003
    x[:, I_VCO] = 1.02  # MR_CC = 6.12
    x[:, I_VGO] = 0.99  # MR_GG = 0.99
    k = compute_kpis(t, x, u, scaling, NOMINAL)
    mr_pi = (102.0 * 1.02 + 3.0 * 0.99) / 20.0
    expected = {"p_CC": 0.3, "MR_CC": 2.0, "MR_GG": 1.0,
                "MR_PI": abs(mr_pi - 5.25) / 5.25 * 100.0}
    assert set(k.static_error_pct) == set(STATIC_ERROR_KEYS)
    for key, value in expected.items():
        assert k.static_error_pct[key] == pytest.approx(value, rel=1e-9), key
    assert k.final_mean["MR_CC"] == pytest.approx(6.12)


@pytest.mark.parametrize(("final_s", "expected_pct"), [(0.1, 0.5), (0.05, 0.75)],
                         ids=["last-100ms", "last-50ms"])
def test_static_error_is_the_time_mean_over_the_final_window(scaling, final_s, expected_pct):
    # a ramp over the last 0.1 s from 1.000 to 1.010: its mean is the midpoint
    t, x, u = run()
    x[:, I_PCC] = np.where(t > 2.9, 1.0 + 0.01 * (t - 2.9) / 0.1, 1.0)
    k = compute_kpis(t, x, u, scaling, NOMINAL, window=KpiWindow(final_window_s=final_s))
    assert k.static_error_pct["p_CC"] == pytest.approx(expected_pct, rel=1e-6)


def test_mixture_ratio_with_zero_flow_at_the_end_reports_none(scaling):
    t, x, u = run()
    x[-200:, I_VGH] = 0.0
    k = compute_kpis(t, x, u, scaling, NOMINAL)
    assert k.static_error_pct["MR_GG"] is None
    assert k.static_error_pct["p_CC"] == pytest.approx(0.0)


def test_nominal_equilibrium_of_the_engine_is_on_the_nominal_setpoint():
    from lpre_plant.model.nlss import engine_scaling
    from lpre_plant.model.parameters import build_engine

    t, x, u = run()
    k = compute_kpis(t, x, u, engine_scaling(build_engine()), NOMINAL)
    assert max(k.static_error_pct.values()) < 1e-9
    assert k.constraints_always_held


# --- constraint verification -----------------------------------------------------


def test_speed_bound_crossed_at_1_9_s_is_verified_from_1_9_s(scaling):
    # omega_H falls through its 1.13 bound at exactly 1.9 s
    t, x, u = run()
    x[:, I_WH] = np.maximum(1.13 + 0.5 * (1.9 - t), 1.0)
    k = compute_kpis(t, x, u, scaling, NOMINAL)
    assert k.constraints_verified_s == pytest.approx(1.9, abs=1e-9)
    assert k.worst_violation["omega_H"] == pytest.approx(0.2)
    assert k.time_violated_s["omega_H"] == pytest.approx(0.4, abs=DT)
    assert k.time_violated_s["p_CC"] == 0.0
    assert k.constraints_hold_at_end and not k.constraints_always_held


def test_mixture_ratio_step_at_1_9_s_is_verified_within_one_sample(scaling):
    t, x, u = run()
    x[t < 1.9, I_VGO] = 1.5  # MR_GG = 1.5 > 1.2
    k = compute_kpis(t, x, u, scaling, NOMINAL)
    assert 1.9 - DT <= k.constraints_verified_s <= 1.9
    assert k.worst_violation["MR_GG"] == pytest.approx(0.3)
    assert k.time_violated_s["MR_GG"] == pytest.approx(0.4, abs=1e-9)


@pytest.mark.parametrize(
    ("t_bad", "expected"),
    [
        pytest.param(lambda t: t < 0.0, 1.5, id="never-violated"),
        pytest.param(lambda t: t < 1.2, 1.5, id="violated-before-window-only"),
        pytest.param(lambda t: t > 2.95, None, id="violated-at-end"),
        pytest.param(lambda t: (t < 1.8) | (t > 2.95), None, id="violated-again-at-end"),
    ],
)
def test_constraint_verification_edge_cases(scaling, t_bad, expected):
    t, x, u = run(t0=1.0)
    x[t_bad(t), I_PCC] = 1.4  # above p_CC_max = 1.3
    k = compute_kpis(t, x, u, scaling, NOMINAL)
    assert k.constraints_verified_s == expected
    assert k.as_dict()["constraints_hold_at_end"] is (expected is not None)


def test_section_rate_limits_count_only_when_rates_are_given(scaling):
    t, x, u = run()
    rate = np.zeros_like(u)
    rate[t < 1.7, 0] = 10.0  # above the VCH sectional velocity limit
    assert compute_kpis(t, x, u, scaling, NOMINAL).constraints_always_held
    k = compute_kpis(t, x, u, scaling, NOMINAL, u_rate=rate)
    assert 1.7 - DT <= k.constraints_verified_s <= 1.7
    assert "rate_VCH" in k.worst_violation


# --- extras and the dict ---------------------------------------------------------


def test_extras_iae_and_max_speed(scaling):
    t, x, u = run()
    x[:, I_PCC] = 0.98  # |error| 0.02 for 1.5 s
    x[:, I_WH] = 1.0 + 0.05 * np.sin(np.pi * (t - 1.5) / 1.5)
    k = compute_kpis(t, x, u, scaling, NOMINAL)
    assert k.iae_p_cc_s == pytest.approx(0.03)
    assert k.max_omega["omega_H"] == pytest.approx(1.05, abs=1e-6)
    assert k.max_omega["omega_O"] == 1.0


def test_as_dict_has_the_design_keys_and_is_json(scaling):
    t, x, u = run()
    d = compute_kpis(t, x, u, scaling, NOMINAL).as_dict()
    for key in ("settling_time_s", "overshoot_pct", "constraints_verified_s"):
        assert isinstance(d[key], float), key
    assert list(d["static_error_pct"]) == list(STATIC_ERROR_KEYS)
    assert d["window"] == {"t_start_s": 1.5, "t_end_s": 3.0, "final_window_s": 0.1,
                           "settling_band_pct": 1.0}
    assert json.loads(json.dumps(d, allow_nan=False)) == d


def test_kpis_are_frozen(scaling):
    t, x, u = run()
    k = compute_kpis(t, x, u, scaling, NOMINAL)
    with pytest.raises(dataclasses.FrozenInstanceError):
        k.overshoot_pct = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        k.static_error_pct["p_CC"] = 1.0  # type: ignore[index]


# --- bad input -------------------------------------------------------------------


def _bad(change):
    def make():
        t, x, u = run()
        args = {"t": t, "x": x, "u": u, "setpoint": NOMINAL}
        change(args)
        return args

    return make


def _set(key, value):
    return lambda a: a.__setitem__(key, value(a) if callable(value) else value)


def _nan_in_x(a):
    a["x"][10, I_PCC] = np.nan


def _inf_in_u(a):
    a["u"][5, 1] = np.inf


def _repeat_time(a):
    a["t"][100] = a["t"][99]


BAD_INPUTS = [
    pytest.param(_set("x", lambda a: a["x"][:, :11]), r"x must have shape \(1501, 12\)",
                 id="x-11-columns"),
    pytest.param(_set("u", lambda a: a["u"][:-1]), r"u must have shape \(1501, 5\)",
                 id="u-one-row-short"),
    pytest.param(_set("t", lambda a: a["t"][:, None]), "t must be a 1-D array", id="t-2d"),
    pytest.param(_set("t", lambda a: a["t"][:1]), "at least 2 samples", id="t-one-sample"),
    pytest.param(_repeat_time, r"t must strictly increase; t\[99\]", id="t-repeats"),
    pytest.param(_set("t", lambda a: a["t"][::-1].copy()), "t must strictly increase",
                 id="t-decreasing"),
    pytest.param(_nan_in_x, "x holds non-finite", id="nan-in-x"),
    pytest.param(_inf_in_u, "u holds non-finite", id="inf-in-u"),
    pytest.param(_set("t", lambda a: a["t"] - 2.0), "before the analysed window", id="ends-early"),
    pytest.param(_set("setpoint", (1.0, 5.25, 6.0)), "4 values, got 3", id="setpoint-3"),
    pytest.param(_set("setpoint", (1.0, 5.25, -6.0, 1.0)), "positive and finite",
                 id="setpoint-negative"),
    pytest.param(_set("setpoint", "nominal"), "setpoint must be 4 numbers", id="setpoint-text"),
    pytest.param(_set("x", "ones"), "must be numeric", id="x-text"),
]


@pytest.mark.parametrize(("change", "match"), BAD_INPUTS)
def test_bad_input_raises_kpi_error(scaling, change, match):
    args = _bad(change)()
    with pytest.raises(KpiError, match=match) as info:
        compute_kpis(args["t"], args["x"], args["u"], scaling, args["setpoint"])
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        pytest.param({"final_window_s": 0.0}, "final_window_s must be a positive", id="final-0"),
        pytest.param({"settling_band_pct": -1.0}, "settling_band_pct", id="band-negative"),
        pytest.param({"t_start_s": math.nan}, "t_start_s must be finite", id="start-nan"),
    ],
)
def test_bad_window_raises_kpi_error(kwargs, match):
    with pytest.raises(KpiError, match=match):
        KpiWindow(**kwargs)


def test_wrong_rate_shape_raises(scaling):
    t, x, u = run()
    with pytest.raises(KpiError, match=r"u_rate must have shape"):
        compute_kpis(t, x, u, scaling, NOMINAL, u_rate=np.zeros((len(t), 4)))
