#!/usr/bin/env python3
"""Step time of the configured MPC in closed loop on the plant, offset-free
correction on against off (the reference of the same run).

Each of the three operating points runs the in-process closed loop 1.5 s to
3 s (`run_closed_loop`, nominal engine, the start towards the point's u_r)
`--repeat` times with the tuning of config/controller.yaml, once as
configured and once with `offset_free` false, one BLAS thread; prints the
per-step time of `MPCController.step` (the controller's own
`solve_time_ms`, wall) as median / p99 / max and the ratio of the medians.
Usage: scripts/bench_offset_free.py [--repeat 3]
"""

from __future__ import annotations

import argparse

import numpy as np

from lpre_controller.bench.campaign import reference_for, single_thread_numerics
from lpre_controller.bench.closed_loop import run_closed_loop
from lpre_controller.registry import build_controller, load_tuning
from lpre_plant.model.run_config import RunConfig

POINTS = {"nominal": (1.0, 5.25, 6.0, 1.0), "minimum": (0.7, 5.25, 6.0, 1.0),
          "maximum": (1.2, 5.25, 6.0, 1.0)}


def step_times_ms(setpoint, offset_free: bool, repeat: int) -> np.ndarray:
    x_r, u_r = reference_for(setpoint)
    values = dict(load_tuning("mpc"), offset_free=offset_free)
    times: list[float] = []
    for _ in range(repeat):
        run = run_closed_loop(build_controller("mpc", values), x_r, u_r,
                              RunConfig(start_sections=tuple(u_r)))
        times += [s.solve_time_ms for s in run.status]
    return np.array(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    single_thread_numerics()
    print("| point | offset-free | steps | median [ms] | p99 [ms] | max [ms] | on / off medians |")
    print("|---|---|---|---|---|---|---|")
    for name, sp in POINTS.items():
        on, off = (step_times_ms(sp, flag, args.repeat) for flag in (True, False))
        for flag, ts in (("on", on), ("off", off)):
            ratio = f"{np.median(on) / np.median(off):.2f}" if flag == "on" else ""
            print(f"| {name} | {flag} | {ts.size} | {np.median(ts):.3f} | "
                  f"{np.percentile(ts, 99):.3f} | {ts.max():.3f} | {ratio} |")


if __name__ == "__main__":
    main()
