#!/usr/bin/env python3
"""Benchmark the MPC's 10 ms step: the fast (DAQP) path, with the IPOPT path as a ratio.

A start-up's worth of steps (150, from 1.5 s to 3 s) is driven in closed loop
on the ZOH linear model of f_s (default) or on f_s itself (--plant fs,
integrated with a stiff BDF solver between steps), from a perturbed initial
state. Each timed step is the whole `MPCController.step`: read the state,
solve, return the command. The IPOPT reference path is timed in the same run
on the same states (every --ipopt-every steps, after the fast repeats). Figures: median, 99th
percentile and maximum [ms], of the wall time and of the process's CPU time
(which time spent by other processes on a shared machine does not inflate);
the targets are median <= 0.5 ms, p99 <= 2 ms. The measurement is
`lpre_controller.bench.mpc_benchmark`.

    python scripts/bench_mpc.py                 # print the table
    python scripts/bench_mpc.py --write-docs    # also update docs/benchmarks.md, "MPC"
"""

from __future__ import annotations

import sys
from pathlib import Path

from lpre_controller.bench.mpc_benchmark import PLANTS, mpc_benchmark, write_mpc_section
from lpre_plant.cli import arg_types

REPO = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    parser = arg_types.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--plant", choices=(*PLANTS, "both"), default="linear",
                        help="plant between steps: ZOH linear model, f_s, or both runs "
                             "(IPOPT timed on the first)")
    parser.add_argument("--seed", type=arg_types.int64, default=3)
    parser.add_argument("--perturbation", type=arg_types.finite_float, default=0.05,
                        help="relative size of the initial-state perturbation")
    parser.add_argument("--ipopt-every", type=arg_types.int64, default=1,
                        help="time the IPOPT path every N steps (0: never)")
    parser.add_argument("--repeats", type=arg_types.int64, default=3)
    parser.add_argument("--write-docs", action="store_true",
                        help="update the MPC section of docs/benchmarks.md")
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.ipopt_every < 0 or not args.perturbation >= 0.0:
        parser.error("--repeats must be >= 1, --ipopt-every >= 0, --perturbation >= 0")
    command = "python scripts/bench_mpc.py " + " ".join(
        a for a in (argv if argv is not None else sys.argv[1:]) if a != "--write-docs")
    plants = PLANTS if args.plant == "both" else (args.plant,)
    text = mpc_benchmark(plants, args.seed, args.perturbation, args.ipopt_every,
                         args.repeats, command.strip())
    print(text)
    if args.write_docs:
        write_mpc_section(text, REPO / "docs" / "benchmarks.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
