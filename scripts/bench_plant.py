#!/usr/bin/env python3
"""Benchmark of the plant integration, 0 to 3 s of the open-loop start-up.

Times, in one run on the same angle history: the default compiled Rosenbrock
ticks, CVODES ticks and the fixed-step 1e-5 s explicit RK4 reference; prints
the real-time factors, the ratio against the reference and the accuracy.
Usage: scripts/bench_plant.py [--repeat N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lpre_plant.model.open_loop_run import PLANT_TICK_S, run_open_loop
from lpre_plant.model.plant import _TO_FC, Plant, build_plant

T_END = 3.0


def replay(plant: Plant, alpha: np.ndarray) -> tuple[float, np.ndarray]:
    plant.reset()
    x = np.empty((len(alpha), 12))
    t0 = time.perf_counter()
    for k, a in enumerate(alpha):
        plant.step(a, PLANT_TICK_S)
        x[k] = plant.measured_state()
    return time.perf_counter() - t0, x


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="best of N timings")
    args = ap.parse_args()
    t0 = time.perf_counter()
    fast = build_plant()
    alpha = run_open_loop(fast, T_END).alpha
    print(f"build + first run (includes compiling the tick): {time.perf_counter() - t0:.2f} s")
    t_fast, x_fast = min((replay(fast, alpha) for _ in range(args.repeat)), key=lambda r: r[0])
    cv = Plant(method="cvodes")
    t_cv, x_cv = replay(cv, alpha)
    ref_step = fast.reference_step_function(1e-5, int(round(PLANT_TICK_S / 1e-5)))
    z = np.r_[fast.initial_state(), 0.0]
    x_ref = np.empty_like(x_fast)
    t1 = time.perf_counter()
    for k, a in enumerate(alpha):
        z = np.asarray(ref_step(z, a))[:, -1]
        x_ref[k] = z[:-1][list(_TO_FC)] / fast.scaling.x_nominal
    t_ref = time.perf_counter() - t1

    def err(x):
        return np.max(np.abs(x[:, :3] - x_ref[:, :3]))

    print(f"\n| integration | wall for {T_END:.0f} s [s] | real-time factor | vs RK4 1e-5 | "
          "max error p_CC, omega [% of nominal] |")
    print("|---|---|---|---|---|")
    for name, t, x in (("ROS2 x4 per 1 ms tick, compiled (default)", t_fast, x_fast),
                       ("CVODES per 1 ms tick", t_cv, x_cv),
                       ("RK4 fixed 1e-5 s (reference)", t_ref, x_ref)):
        print(f"| {name} | {t:.3f} | {T_END / t:.1f} | {t_ref / t:.1f}x faster | "
              f"{100 * err(x):.4f} |")


if __name__ == "__main__":
    main()
