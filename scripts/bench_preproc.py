#!/usr/bin/env python3
"""Benchmark of the preprocessor: solve time per setpoint, cold and warm, over a grid.

Cold: a preprocessor in cold mode (continuation from nominal every time).
Warm: one preprocessor that solves the grid in order, each point continued
from the nearest point solved before. Also times refusals and the start-up
(building the CasADi functions and solving nominal). Each figure is the
median over --repeat runs per setpoint; the grid is the supported envelope
of docs/preprocessor.md. The measurement is `lpre_preproc.benchmark`.

Usage: scripts/bench_preproc.py [--repeat N] [--write docs/benchmarks.md]
       scripts/bench_preproc.py --envelope   (feasible MR_PI windows, markdown)
"""

from __future__ import annotations

import sys
from pathlib import Path

from lpre_plant.cli import arg_types
from lpre_preproc.benchmark import (
    envelope_table,
    solve_time_section,
    time_preprocessor,
    write_section,
)


def main(argv: list[str] | None = None) -> int:
    ap = arg_types.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=arg_types.positive_int, default=5,
                    help="runs per setpoint (median)")
    ap.add_argument("--write", type=Path, default=None,
                    help="markdown file whose Preprocessor section is replaced")
    ap.add_argument("--envelope", action="store_true",
                    help="print the feasible MR_PI windows instead (markdown)")
    args = ap.parse_args(argv)
    if args.envelope:
        print(envelope_table())
        return 0
    words = ["scripts/bench_preproc.py", *(sys.argv[1:] if argv is None else argv)]
    section = solve_time_section(time_preprocessor(args.repeat),
                                 " ".join([".venv/bin/python", *words]), args.repeat)
    print(section)
    if args.write is not None:
        write_section(args.write, section)
        print(f"wrote the Preprocessor section of {args.write}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
