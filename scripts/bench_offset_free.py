#!/usr/bin/env python3
"""Step time of the configured MPC in closed loop on the plant, offset-free
correction on against off (the reference of the same run).

Each of the three operating points runs the in-process closed loop 1.5 s to
3 s (`run_closed_loop`, nominal engine, the start towards the point's u_r)
`--repeat` times with the tuning of config/controller.yaml, once as
configured and once with `offset_free` false, one BLAS thread; prints the
per-step time of `MPCController.step` (the controller's own
`solve_time_ms`, wall) as median / p99 / max and the ratio of the medians
(`lpre_controller.bench.mpc_benchmark.offset_free_rows`).
Usage: scripts/bench_offset_free.py [--repeat 3]
"""

from __future__ import annotations

from lpre_controller.bench.mpc_benchmark import offset_free_rows
from lpre_plant.cli.tables import repeat_table_main

if __name__ == "__main__":
    repeat_table_main(__doc__.splitlines()[0], offset_free_rows)
