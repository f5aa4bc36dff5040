"""The valve servos (lpre_plant.model.servo) against a 5-vector numpy reference of the
model in the module's docstring, written here: the same angles and rates to the bit over
long random command histories with the rate limits, both stroke ends, the opening delays
and the servo faults acting, some of them from inside a tick."""

from __future__ import annotations

import numpy as np
import pytest

from lpre_plant.errors import ModelError
from lpre_plant.model.faults import Faults
from lpre_plant.model.servo import ServoParameters, ValveServo

T_TOL_S = 1e-9  # the servo's tolerance on fault times (servo.py)


class NumpyServo:
    """The model on 5-vectors, one semi-implicit Euler substep at a time: velocity (rate
    limit, 0 when stuck), then angle (stroke bounds, rate 0 at a bound); a held valve
    follows 0 until its command has asked it to open for its delay."""

    def __init__(self, params: ServoParameters, delay, faults: Faults) -> None:
        self.p = params
        self.alpha = np.zeros(5)
        self.rate = np.zeros(5)
        self.delay = np.asarray(delay, dtype=float)
        self.asked = np.zeros(5)
        self.held = self.delay > 0.0
        sch = faults.servo_schedule()
        self.sch = sch if sch.any else None
        self.t = 0.0

    def step(self, cmd, dt: float, t: float | None = None) -> np.ndarray:
        p = self.p
        if t is not None:
            self.t = t
        cmd = np.clip(np.asarray(cmd, dtype=float), 0.0, p.alpha_max_rad)
        n = max(1, int(np.ceil(dt / p.substep_s - 1e-9)))
        h = dt / n
        a, r = self.alpha, self.rate
        for i in range(n):
            self.asked = self.asked + np.where(self.held & (cmd > 0.0), h, 0.0)
            self.held = self.held & (self.asked < self.delay)
            c_eff = np.where(self.held, 0.0, cmd)
            if self.sch is None:
                # without faults the coefficients are wn^2 and 2 zeta wn as written
                k = p.natural_frequency_rad_s**2
                c = 2.0 * p.damping * p.natural_frequency_rad_s
                r_max, stuck = p.rate_max_rad_s, np.zeros(5, dtype=bool)
            else:
                ts = self.t + i * h
                degraded = ts >= self.sch.degraded_from_s - T_TOL_S
                stuck = ts >= self.sch.stuck_from_s - T_TOL_S
                wn = p.natural_frequency_rad_s * np.where(degraded, self.sch.bandwidth_factor,
                                                          1.0)
                k, c = wn * wn, 2.0 * p.damping * wn
                r_max = p.rate_max_rad_s * np.where(degraded, self.sch.rate_factor, 1.0)
            r = r + h * (k * (c_eff - a) - c * r)
            r = np.clip(r, -r_max, r_max)
            r = np.where(stuck, 0.0, r)
            a = a + h * r
            hit = (a < 0.0) | (a > p.alpha_max_rad)
            a = np.clip(a, 0.0, p.alpha_max_rad)
            r = np.where(hit, 0.0, r)
        self.alpha, self.rate = a, r
        self.t += dt
        return a.copy()


def _history(seed: int, n: int, a_max: np.ndarray):
    """n ticks of (command, dt): after a full opening and closing, commands held for
    random runs of ticks, drawn beyond both stroke ends (clipped), some steps and some
    ramps; dt mostly the 1 ms tick, also ticks that are no whole number of substeps and
    one shorter than a substep."""
    rng = np.random.default_rng(seed)
    # first beyond full opening, then beyond closed: every valve at both stroke ends
    out = [(1.3 * a_max, 1e-3)] * 1200 + [(-0.3 * a_max, 1e-3)] * 1000
    cmd = out[-1][0]
    while len(out) < n:
        start, target = cmd, rng.uniform(-0.3, 1.3, 5) * a_max
        ramp = rng.random() < 0.5
        for w in np.linspace(0.0, 1.0, int(rng.integers(2, 60)))[1:] if ramp else [1.0]:
            cmd = start + w * (target - start)
            for _ in range(int(rng.integers(1, 40))):
                dt = float(rng.choice([1e-3, 1e-3, 1e-3, 7e-4, 2.5e-3, 1e-4]))
                out.append((cmd, dt))
    return out[:n]


def _compare(servo: ValveServo, ref: NumpyServo, history, t_at: dict[int, float]):
    """Steps both (from the clock t_at[k] at tick k when given), asserts equality to the
    bit; returns each tick's start time, angles and rates."""
    starts, alphas, rates = [], [], []
    for k, (cmd, dt) in enumerate(history):
        t = t_at.get(k)
        starts.append(servo.t if t is None else t)
        got, want = servo.step(cmd, dt, t=t), ref.step(cmd, dt, t=t)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(servo.rate, ref.rate)
        alphas.append(got)
        rates.append(servo.rate)
    assert servo.t == ref.t
    return np.array(starts), np.array(alphas), np.array(rates)


PARAMS = [ServoParameters(),
          # a slower, less damped servo with unequal rate limits and substeps of 0.3 ms
          ServoParameters(natural_frequency_rad_s=23.7, damping=0.71,
                          rate_max_rad_s=np.array([2.0, 3.1, 4.4, 2.3, 6.0]), substep_s=3e-4)]


@pytest.mark.parametrize("params", PARAMS, ids=["nominal", "other"])
def test_fault_free_steps_are_the_numpy_model_to_the_bit(params):
    a_max = params.alpha_max_rad
    # delays from none to longer than some command runs: held across ticks, released
    # inside one, and a valve whose command never asks it to open for long enough early on
    delay = np.array([0.0, 0.0173, 0.05, 0.31, 1e-4])
    history = _history(1, 6000, a_max)
    servo, ref = ValveServo(params, opening_delay_s=delay), NumpyServo(params, delay, Faults())
    _, alphas, rates = _compare(servo, ref, history, {})
    # the limits were hit: both stroke ends and the rate limit of every valve
    assert np.all((alphas == 0.0).any(axis=0)) and np.all((alphas == a_max).any(axis=0))
    assert np.all((np.abs(rates) == params.rate_max_rad_s).any(axis=0))
    # and the delays held valves whose command asked them to open
    first_open = np.argmax(np.array([c for c, _ in history]) > 0.0, axis=0)
    assert alphas[first_open[3], 3] == 0.0
    no_delay = ValveServo(params)
    assert not np.array_equal([no_delay.step(c, dt) for c, dt in history[:400]], alphas[:400])


def test_faulty_steps_are_the_numpy_model_to_the_bit():
    faults = Faults.from_mapping([
        # onsets inside a tick (0.5003 s) and on a tick, a valve degraded then stuck
        {"kind": "servo_degraded", "valve": "VCH", "t_s": 0.5003, "bandwidth_factor": 0.3,
         "rate_factor": 0.4},
        {"kind": "servo_degraded", "valve": "VGO", "t_s": 0.8, "bandwidth_factor": 0.7},
        {"kind": "valve_stuck", "valve": "VGO", "t_s": 1.2345},
        {"kind": "servo_degraded", "valve": "VGC", "t_s": 1.0, "rate_factor": 0.5},
        {"kind": "valve_stuck", "valve": "VGC", "t_s": 2.0},
    ])
    params = ServoParameters()
    delay = np.array([0.0, 0.02, 0.3, 0.0, 0.9])
    history = _history(2, 4000, params.alpha_max_rad)
    servo = ValveServo(params, opening_delay_s=delay, faults=faults)
    ref = NumpyServo(params, delay, faults)
    # the clock set twice: back before the onsets (they act again) and forward
    back = 2200
    starts, alphas, rates = _compare(servo, ref, history, {back: 0.3, 3000: 1.9})
    assert starts[back - 1] > 2.0  # both stuck onsets passed before the clock went back
    i = 3  # VGO: stuck from 1.2345 s, its angle frozen till the clock goes back
    frozen = np.flatnonzero(starts[:back] >= 1.2345)
    assert np.all(alphas[frozen, i] == alphas[frozen[0], i]) and np.all(rates[frozen, i] == 0.0)
    # free again from the clock's 0.3 s to its jump to 1.9 s (stuck again from there)
    assert np.any(np.diff(alphas[back:3000, i]) != 0.0)
    assert np.all(alphas[3000:, i] == alphas[3000, i])


def test_state_is_read_as_new_arrays_and_set_by_reset():
    servo = ValveServo()
    a = servo.step(np.full(5, 0.3), 1e-3)
    alpha, rate = servo.alpha, servo.rate
    np.testing.assert_array_equal(alpha, a)
    alpha[0] = 9.0
    a[1] = 9.0
    rate[2] = 9.0
    assert servo.alpha[0] != 9.0 and servo.alpha[1] != 9.0 and servo.rate[2] != 9.0
    servo.reset(np.full(5, 0.2), rate=np.full(5, 0.1))
    np.testing.assert_array_equal(servo.alpha, np.full(5, 0.2))
    np.testing.assert_array_equal(servo.rate, np.full(5, 0.1))
    servo.reset(np.full(5, 0.4))
    np.testing.assert_array_equal(servo.rate, np.zeros(5))


def test_bad_commands_are_refused():
    servo = ValveServo()
    with pytest.raises(ModelError, match="alpha_cmd: expected 5 valve angles, got 4"):
        servo.step(np.zeros(4), 1e-3)
    with pytest.raises(ModelError, match="alpha_cmd: angles must be finite"):
        servo.step(np.r_[np.zeros(4), np.nan], 1e-3)
    with pytest.raises(ModelError, match="dt must be > 0 s"):
        servo.step(np.zeros(5), 0.0)
    with pytest.raises(ModelError, match="t must be a finite time"):
        servo.step(np.zeros(5), 1e-3, t=np.inf)
    assert servo.t == 0.0 and np.all(servo.alpha == 0.0)  # nothing stepped
    # a command of another shape with 5 angles is taken as the 5 angles
    np.testing.assert_array_equal(ValveServo().step(np.full((5, 1), 0.3), 1e-3),
                                  ValveServo().step([0.3] * 5, 1e-3))
