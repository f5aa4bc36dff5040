"""The sensor model of issue #15 (lpre_plant.model.sensors): the ideal sensor is exact,
the noise has the configured spread and seed, bias, drift, frozen and dropped channels
and the delay do what the spec says, and bad specs are refused naming the key."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lpre_plant.errors import ModelError
from lpre_plant.model.scaling import N_X, STATE_NAMES
from lpre_plant.model.sensors import CHANNEL_KIND, SensorModel, SensorSpec

TICK_S = 1e-3
T0_S = 1.5
I_PCC = STATE_NAMES.index("p_CC")
I_PGG = STATE_NAMES.index("p_GG")


def _truth(k: int) -> np.ndarray:
    """A true state that changes every tick (so a delay or a hold is visible)."""
    return 1.0 + 0.01 * np.sin(0.05 * k + np.arange(N_X))


def _run(spec: SensorSpec, n: int, run_seed: int = -1, truth=_truth):
    model = SensorModel(spec, run_seed)
    ys = np.array([model.measure(k, T0_S + k * TICK_S, truth(k)) for k in range(n)])
    return model, ys


def test_ideal_sensor_returns_the_true_state_bit_for_bit():
    rng = np.random.default_rng(3)
    model = SensorModel(SensorSpec.ideal(), run_seed=7)
    for k in range(50):
        x = rng.normal(1.0, 0.3, N_X)
        x[k % N_X] = -0.0  # even a negative zero passes unchanged
        y = model.measure(k, T0_S + k * TICK_S, x)
        assert y.tobytes() == x.tobytes()
        assert y is not x


def test_noise_has_the_configured_spread_per_channel():
    spec = SensorSpec.bench_class(seed=2)
    n = 20_000
    _, ys = _run(spec, n, truth=lambda k: np.ones(N_X))
    sigma = np.array(spec.sigma)
    std = (ys - 1.0).std(axis=0)
    # relative standard error of a sample std is 1/sqrt(2n) = 0.5 %: 3 % is six of them
    assert std == pytest.approx(sigma, rel=0.03)
    assert np.all(np.abs((ys - 1.0).mean(axis=0)) < 5.0 * sigma / math.sqrt(n))
    # white: consecutive samples are uncorrelated (|r| < 5 / sqrt(n))
    e = (ys - 1.0) / sigma
    lag1 = np.mean(e[1:] * e[:-1], axis=0)
    assert np.all(np.abs(lag1) < 5.0 / math.sqrt(n))


def test_same_seeds_give_the_same_noise_other_seeds_other_noise():
    spec = SensorSpec.bench_class(seed=4)
    _, a = _run(spec, 300, run_seed=11)
    _, b = _run(spec, 300, run_seed=11)
    assert a.tobytes() == b.tobytes()
    _, other_sensor = _run(SensorSpec.bench_class(seed=5), 300, run_seed=11)
    _, other_run = _run(spec, 300, run_seed=12)
    _, nominal_a = _run(spec, 300, run_seed=-1)
    _, nominal_b = _run(spec, 300, run_seed=-5)
    for other in (other_sensor, other_run, nominal_a):
        assert not np.any(other == a)
    assert nominal_a.tobytes() == nominal_b.tobytes()  # every negative seed: the nominal run


def test_reset_restarts_the_stream_and_the_delay_line():
    spec = SensorSpec.bench_class(seed=1)
    model, first = _run(spec, 40, run_seed=3)
    model.reset()
    again = np.array([model.measure(k, T0_S + k * TICK_S, _truth(k)) for k in range(40)])
    assert again.tobytes() == first.tobytes()


def test_a_fault_on_one_channel_leaves_the_noise_of_the_others_unchanged():
    spec = SensorSpec.bench_class(seed=6)
    _, plain = _run(spec, 200)
    _, faulty = _run(spec.with_channel("frozen_from_s", "p_CC", T0_S + 0.05), 200)
    others = [i for i in range(N_X) if i != I_PCC]
    assert faulty[:, others].tobytes() == plain[:, others].tobytes()


def test_bias_is_a_constant_offset_of_its_channel():
    spec = SensorSpec().with_channel("bias", "p_CC", 0.01)
    _, ys = _run(spec, 100)
    truth = np.array([_truth(k) for k in range(100)])
    expected = truth.copy()
    expected[:, I_PCC] += 0.01
    np.testing.assert_array_equal(ys, expected)


def test_drift_grows_linearly_from_its_start_time():
    spec = SensorSpec(drift_per_s=SensorSpec().with_channel("drift_per_s", "p_GG", 0.02)
                      .drift_per_s, drift_from_s=1.6)
    _, ys = _run(spec, 300, truth=lambda k: np.ones(N_X))
    t = T0_S + TICK_S * np.arange(300)
    expected = np.where(t >= 1.6 - 1e-9, 0.02 * (t - 1.6), 0.0)
    np.testing.assert_allclose(ys[:, I_PGG] - 1.0, expected, rtol=0, atol=1e-15)
    assert ys[-1, I_PGG] - 1.0 == pytest.approx(0.02 * 0.199)
    assert np.all(np.delete(ys, I_PGG, axis=1) == 1.0)


def test_frozen_channel_holds_its_last_output_from_the_freeze_time():
    t_f = 2.0  # tick 500 of a run started at 1.5 s (t = 1.5 + 500e-3 carries rounding)
    spec = SensorSpec.bench_class(seed=3).with_channel("frozen_from_s", "p_CC", t_f)
    model, ys = _run(spec, 600)
    k_f = 500
    assert np.all(ys[k_f:, I_PCC] == ys[k_f - 1, I_PCC])
    assert len(set(ys[:k_f, I_PCC])) == k_f  # it was moving before
    assert np.std(np.diff(ys[k_f:, I_PGG])) > 0.0  # the others still move
    assert model.frozen[I_PCC] and model.frozen.sum() == 1
    assert not model.dropped.any()  # a stuck sensor does not say so


def test_dropped_channel_holds_the_last_good_value_and_is_flagged():
    spec = SensorSpec().with_channel("dropped_from_s", "p_GG", 1.55)
    model = SensorModel(spec)
    flags, ys = [], []
    for k in range(100):
        ys.append(model.measure(k, T0_S + k * TICK_S, _truth(k)))
        flags.append(model.dropped[I_PGG])
    ys_arr = np.array(ys)
    assert flags == [k >= 50 for k in range(100)]
    assert np.all(ys_arr[50:, I_PGG] == _truth(49)[I_PGG])
    assert np.all(np.isfinite(ys_arr))  # never NaN: the topic contract refuses it


@pytest.mark.parametrize("delay", [1, 3, 10])
def test_the_delay_delays_by_exactly_the_configured_ticks(delay):
    spec = SensorSpec(delay_ticks=delay)
    _, ys = _run(spec, 80)
    truth = np.array([_truth(k) for k in range(80)])
    np.testing.assert_array_equal(ys[delay:], truth[:-delay])
    np.testing.assert_array_equal(ys[:delay], np.tile(truth[0], (delay, 1)))


def test_ticks_must_come_once_each_and_in_order():
    model = SensorModel(SensorSpec.bench_class())
    model.measure(0, T0_S, np.ones(N_X))
    with pytest.raises(ModelError, match=r"tick 2 out of order, expected 1"):
        model.measure(2, T0_S + 2 * TICK_S, np.ones(N_X))
    with pytest.raises(ModelError, match=r"x_true must be 12 finite numbers"):
        model.measure(1, T0_S + TICK_S, np.full(N_X, np.nan))


def test_bench_class_gives_derived_channels_a_larger_sigma_than_measured_ones():
    spec = SensorSpec.bench_class()
    sig = dict(zip(STATE_NAMES, spec.sigma, strict=True))
    measured = [sig[n] for n in STATE_NAMES if CHANNEL_KIND[n] == "measured"]
    derived = [sig[n] for n in STATE_NAMES if CHANNEL_KIND[n] == "derived"]
    assert min(derived) > max(measured)
    assert sig["p_CC"] == pytest.approx(0.00375)  # 0.25 % of a 1.5 x nominal full scale
    assert not any(spec.bias) and spec.delay_ticks == 0  # noise only
    assert SensorSpec.ideal().is_ideal and not spec.is_ideal


def test_mapping_round_trip_of_a_scenario_spec():
    d = {"preset": "bench_class", "seed": 9, "bias": {"p_CC": 0.01},
         "drift_per_s": {"p_GG": -0.002}, "drift_from_s": 2.0,
         "frozen_from_s": {"omega_H": 2.1}, "dropped_from_s": {"mdot_VGO": 2.2},
         "delay_ticks": 4, "sigma": {"mdot_VGC": 0.05}}
    spec = SensorSpec.from_mapping(d)
    assert spec.sigma[STATE_NAMES.index("mdot_VGC")] == 0.05
    assert spec.sigma[I_PCC] == SensorSpec.bench_class().sigma[I_PCC]  # from the preset
    assert spec.bias[I_PCC] == 0.01 and spec.delay_ticks == 4 and spec.seed == 9
    assert spec.frozen_from_s[0] == 2.1 and math.isinf(spec.frozen_from_s[1])
    assert SensorSpec.from_mapping(spec.to_mapping()) == spec
    assert SensorSpec.from_mapping(None) == SensorSpec.ideal()
    assert SensorSpec.from_mapping({}) == SensorSpec.ideal()


@pytest.mark.parametrize(("section", "message"), [
    ({"noise": 0.1}, r"^sensors\.noise: unknown key"),
    ({"sigma": {"p_CC": -0.001}}, r"^sensors\.sigma\.p_CC: must be >= 0, got -0\.001"),
    ({"sigma": {"p_XX": 0.001}}, r"^sensors\.sigma\.p_XX: unknown channel"),
    ({"bias": {"p_CC": "high"}}, r"^sensors\.bias\.p_CC: expected a number, got 'high'"),
    ({"bias": {"p_CC": True}}, r"^sensors\.bias\.p_CC: expected a number"),
    ({"bias": {"p_CC": float("nan")}}, r"^sensors\.bias\.p_CC: expected a finite number"),
    ({"bias": [0.0] * 12}, r"^sensors\.bias: expected a mapping channel -> value"),
    ({"frozen_from_s": {"p_CC": -1.0}}, r"^sensors\.frozen_from_s\.p_CC: a time must be >= 0"),
    ({"dropped_from_s": {"p_GG": -0.5}}, r"^sensors\.dropped_from_s\.p_GG: a time must be"),
    ({"drift_from_s": -2.0}, r"^sensors\.drift_from_s: a time must be >= 0"),
    ({"delay_ticks": 2.5}, r"^sensors\.delay_ticks: expected an integer, got 2\.5"),
    ({"delay_ticks": -1}, r"^sensors\.delay_ticks: must be >= 0, got -1"),
    ({"seed": "one"}, r"^sensors\.seed: expected an integer"),
    ({"preset": "lab"}, r"^sensors\.preset: expected one of ideal, bench_class, got 'lab'"),
    ("bench_class", r"^sensors: expected a mapping"),
])
def test_bad_sections_are_refused_in_one_line_naming_the_key(section, message):
    with pytest.raises(ModelError, match=message) as err:
        SensorSpec.from_mapping(section)
    assert "\n" not in str(err.value)


def test_bad_constructor_values_are_refused_naming_the_field():
    with pytest.raises(ModelError, match=r"^sensors\.sigma: expected 12 numbers, got 3"):
        SensorSpec(sigma=(0.1, 0.1, 0.1))
    with pytest.raises(ModelError, match=r"^sensors\.sigma\.omega_O: must be >= 0"):
        SensorSpec().with_channel("sigma", "omega_O", -1.0)
    with pytest.raises(ModelError, match=r"^sensors\.gain: not a per-channel field"):
        SensorSpec().with_channel("gain", "p_CC", 1.0)
    with pytest.raises(ModelError, match=r"^seed: expected an integer"):
        SensorModel(SensorSpec(), run_seed=1.5)
