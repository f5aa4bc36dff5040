"""The in-process closed loop with the run's sensors (bench.closed_loop, issue #15).

* ideal sensors: the measurements are the true state bit for bit, and the run is
  the one the loop gave before sensors existed (the state the controller steps on
  is the plant's);
* noisy sensors: the controller is handed y (what the sensors give), x stays the
  true state, and y - x has the spec's sigma;
* a run from t = 0 and one from the hand-over (1.5 s) are bit-identical from 1.5 s
  on, in state and in measurements (the sensors stepped through the ticks before
  t_start by run_start), with ideal and with noisy sensors.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from lpre_controller.bench.closed_loop import run_closed_loop
from lpre_controller.registry import build_controller
from lpre_plant.model.run_config import RunConfig
from lpre_plant.model.sensors import SensorSpec

T_END = 1.6  # 10 closed-loop steps after the hand-over at 1.5 s
NOISY = SensorSpec.bench_class(seed=3)


class _Recorder:
    """A controller that remembers what it was handed at each step."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.seen: list[tuple[float, np.ndarray]] = []

    def __getattr__(self, name: str) -> Any:
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def step(self, x, t):
        self.seen.append((t, np.array(x, dtype=float)))
        return self.inner.step(x, t)


def _run(kind: str, sensors: SensorSpec, t_start: float, controller: Any = None):
    cfg = RunConfig(t_start_s=t_start, t_end_s=T_END, sensors=sensors)
    ctrl = build_controller(kind) if controller is None else controller
    return run_closed_loop(ctrl, np.ones(12), np.ones(5), cfg)


def test_ideal_sensors_measure_the_true_state_bit_for_bit():
    rec = _Recorder(build_controller("mpc"))
    run = _run("mpc", SensorSpec(), 1.5, rec)
    assert run.y is not None
    np.testing.assert_array_equal(run.y, run.x)
    k = [run.config.tick_index(t) for t, _ in rec.seen]
    np.testing.assert_array_equal(np.array([x for _, x in rec.seen]), run.x[k])


def test_the_controller_gets_the_measurement_and_x_stays_true():
    rec = _Recorder(build_controller("mpc"))
    noisy = _run("mpc", NOISY, 1.5, rec)
    ideal = _run("mpc", SensorSpec(), 1.5)
    assert noisy.y is not None
    k = [noisy.config.tick_index(t) for t, _ in rec.seen]
    np.testing.assert_array_equal(np.array([x for _, x in rec.seen]), noisy.y[k])
    # the first sample is the same plant state whatever the sensors
    np.testing.assert_array_equal(noisy.x[0], ideal.x[0])
    # the noise is the spec's: y - x over the run's 101 samples, within 4 sigma of sigma
    z = (noisy.y - noisy.x) / np.array(NOISY.sigma)
    assert np.all(np.abs(np.std(z, axis=0) - 1.0) < 4.0 / np.sqrt(2 * len(z)))
    # the noisy measurements move the commands: the controller acted on y
    assert np.max(np.abs(noisy.u_cmd - ideal.u_cmd)) > 1e-6


@pytest.mark.parametrize("sensors", [SensorSpec(), NOISY], ids=["ideal", "bench_class"])
def test_a_run_from_zero_equals_a_run_from_the_hand_over(sensors):
    whole = _run("pid", sensors, 0.0)
    late = _run("pid", sensors, 1.5)
    k0 = whole.config.tick_index(1.5)
    assert whole.t[k0] == late.t[0] == 1.5
    np.testing.assert_array_equal(whole.x[k0:], late.x)
    assert whole.y is not None and late.y is not None
    np.testing.assert_array_equal(whole.y[k0:], late.y)
    closed = whole.closed
    assert closed is not None
    np.testing.assert_array_equal(whole.u_cmd[closed], late.u_cmd)
