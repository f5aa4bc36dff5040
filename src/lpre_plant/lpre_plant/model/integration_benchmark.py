"""Benchmark of the plant integration, 0 to 3 s of the open-loop start-up.

`integration_rows` times, in one run on the same angle history: the default
compiled Rosenbrock ticks, CVODES ticks and the fixed-step 1e-5 s explicit
RK4 reference, and tabulates the real-time factors, the ratio against the
reference and the accuracy (max |difference| on p_CC, omega_H, omega_O, in %
of nominal).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np

from lpre_plant.model.open_loop_run import PLANT_TICK_S, run_open_loop
from lpre_plant.model.plant import Plant, build_plant

__all__ = ["T_END_S", "REFERENCE_STEP_S", "replay", "integration_rows"]

T_END_S = 3.0
#: The explicit RK4 reference's fixed step [s].
REFERENCE_STEP_S = 1e-5


def replay(plant: Plant, alpha: np.ndarray, ignition_s: np.ndarray) -> tuple[float, np.ndarray]:
    """(wall time [s], measured states) of `plant` reset and stepped through the angles,
    with the starter and igniters lit at ignition_s (`Plant.ignition_times` of the run)."""
    plant.reset()
    plant.set_ignition_times(ignition_s)
    x = np.empty((len(alpha), 12))
    t0 = time.perf_counter()
    for k, a in enumerate(alpha):
        plant.step(a, PLANT_TICK_S)
        x[k] = plant.measured_state()
    return time.perf_counter() - t0, x


def integration_rows(repeat: int) -> Iterator[str]:
    """The build time, then the markdown table (best of `repeat` for the default)."""
    t0 = time.perf_counter()
    fast = build_plant()
    alpha = run_open_loop(fast, T_END_S).alpha
    lit = fast.ignition_times()
    yield f"build + first run (includes compiling the tick): {time.perf_counter() - t0:.2f} s"
    t_fast, x_fast = min((replay(fast, alpha, lit) for _ in range(repeat)), key=lambda r: r[0])
    cv = Plant(method="cvodes")
    t_cv, x_cv = replay(cv, alpha, lit)
    ref_step = fast.reference_step_function(REFERENCE_STEP_S,
                                            int(round(PLANT_TICK_S / REFERENCE_STEP_S)))
    z = np.r_[fast.initial_state(), 0.0]
    x_ref = np.empty_like(x_fast)
    t1 = time.perf_counter()
    for k, a in enumerate(alpha):
        z = np.asarray(ref_step(z, a))[:, -1]
        x_ref[k] = fast.measured_state(z[:-1])
    t_ref = time.perf_counter() - t1

    def err(x: np.ndarray) -> float:
        return np.max(np.abs(x[:, :3] - x_ref[:, :3]))

    yield (f"\n| integration | wall for {T_END_S:.0f} s [s] | real-time factor | vs RK4 1e-5 | "
           "max error p_CC, omega [% of nominal] |")
    yield "|---|---|---|---|---|"
    for name, t, x in (("ROS2 x4 per 1 ms tick, compiled (default)", t_fast, x_fast),
                       ("CVODES per 1 ms tick", t_cv, x_cv),
                       ("RK4 fixed 1e-5 s (reference)", t_ref, x_ref)):
        yield (f"| {name} | {t:.3f} | {T_END_S / t:.1f} | {t_ref / t:.1f}x faster | "
               f"{100 * err(x):.4f} |")
