#!/usr/bin/env python3
"""Step time of the configured MPC in closed loop with a gap between its steps.

The in-process closed loop 0 to 3 s at the nominal point (`run_closed_loop`, the tuning
of config/controller.yaml, one BLAS thread), `--repeat` times per gap, the gaps
interleaved: before each closed-loop step nothing, a 9 ms sleep, a 9 ms busy spin, or a
pass over a 64 MB buffer. Prints median / p99 of the controller's own `solve_time_ms`
(wall) and of the thread's CPU time per step
(`lpre_controller.bench.mpc_benchmark.step_gap_rows`): what the SIL graph's controller,
which steps once per control period, pays against the in-process loop.
Usage: scripts/bench_step_gap.py [--repeat 3]
"""

from __future__ import annotations

from lpre_controller.bench.mpc_benchmark import step_gap_rows
from lpre_plant.cli.tables import repeat_table_main

if __name__ == "__main__":
    repeat_table_main(__doc__.splitlines()[0], step_gap_rows)
