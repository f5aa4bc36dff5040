#!/usr/bin/env python3
"""Benchmark of the plant integration, 0 to 3 s of the open-loop start-up.

Times, in one run on the same angle history: the default compiled Rosenbrock
ticks, CVODES ticks and the fixed-step 1e-5 s explicit RK4 reference; prints
the real-time factors, the ratio against the reference and the accuracy
(`lpre_plant.model.integration_benchmark`).
Usage: scripts/bench_plant.py [--repeat N]
"""

from __future__ import annotations

from lpre_plant.cli import arg_types
from lpre_plant.model.integration_benchmark import integration_rows


def main() -> None:
    ap = arg_types.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=arg_types.positive_int, default=3, help="best of N timings")
    args = ap.parse_args()
    for line in integration_rows(args.repeat):
        print(line, flush=True)


if __name__ == "__main__":
    main()
