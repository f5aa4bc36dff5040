#!/usr/bin/env python3
"""The seed paper's comparison (Table 1, Figs. 3-5) on this bench: scripts/compare.py --out DIR.

Open loop against MPC at the nominal (p_CC_r = 1), minimum (0.7) and maximum
(1.2) points with MR_PI_r = 5.25, MR_CC_r = 6, MR_GG_r = 1, plus PID and LQR
columns, each an in-process closed loop of the continuous phase 1.5 s to 3 s
(`lpre_controller.bench.campaign.run_one`, scored on the one scoring path
scripts/report.py scores a recording with). The open loop holds the
preprocessor's u_r: the engine's nominal command u = 1 at the nominal point,
the preprocessor's command elsewhere (seed paper Sec. 4.1). A controller that
cannot be built is reported as missing in the table instead of ending the script.

Writes DIR/table.md (ours, and ours next to the paper's Table 1), DIR/table.csv
(one row per point, controller and indicator, with the paper's value where it
has one), DIR/kpis.json and the figures DIR/p_cc_tracking.png,
DIR/mixture_ratios_nominal.png and DIR/speeds_maximum.png, and prints the
table and the issue's targets as measured. --record C:POINT ... (or --record
all) re-runs cases in the full ROS graph (scripts/sil.py) into DIR/record/,
each recorded to MCAP and scored by scripts/report.py, and prints how far the
recorded KPIs are from the in-process ones. The work is
`lpre_controller.bench.comparison`. Exit status 0, 2 for a bad option (one
line), an unwritable --out (checked, and created, before any case runs) or an
executor that cannot be made.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from lpre_controller.bench.campaign import START_MODES
from lpre_controller.bench.comparison import (
    CONTROLLERS,
    ComparisonRequest,
    record_cases,
    run_comparison,
)
from lpre_controller.bench.operating_points import POINT_NAMES
from lpre_controller.errors import ControllerError
from lpre_plant.cli.arg_types import ArgumentParser, int64, output_folder, positive_int
from lpre_plant.errors import OutputFolderError

ROOT = Path(__file__).resolve().parent.parent


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=output_folder, required=True, help="output folder")
    ap.add_argument("--seed", type=int64, default=-1,
                    help="dispersion seed of every case (default -1: the nominal engine)")
    ap.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    ap.add_argument("--workers", type=positive_int, default=None,
                    help="local worker processes (default: all cores)")
    ap.add_argument("--serial", action="store_true", help="run the cases in this process")
    ap.add_argument("--start", choices=START_MODES, default="reference",
                    help="start sequence towards each point's u_r (default, as the paper's "
                         "open loop) or u = 1 at every point")
    ap.add_argument("--record", nargs="*", default=(), metavar="C:POINT",
                    help="also run these cases in the full ROS graph (scripts/sil.py), "
                         "e.g. mpc:nominal ol:maximum; 'all': every case of the table")
    args = ap.parse_args(argv)
    if "all" in args.record:
        args.record = [f"{c}:{p}" for p in POINT_NAMES for c in args.controllers]
    for item in args.record:
        c, _, p = item.partition(":")
        if c not in CONTROLLERS or p not in POINT_NAMES:
            ap.error(f"--record expects CONTROLLER:POINT with a controller in "
                     f"{', '.join(CONTROLLERS)} and a point in {', '.join(POINT_NAMES)}, "
                     f"got {item!r}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    request = ComparisonRequest(controllers=tuple(args.controllers), seed=args.seed,
                                start=args.start, serial=args.serial, workers=args.workers)
    try:
        comparison = run_comparison(request, args.out)
    except (ControllerError, OutputFolderError) as err:
        print(f"compare.py: {err}", file=sys.stderr)
        return 2
    for line in comparison.missing:
        print(f"compare.py: {line}", file=sys.stderr)
    print(comparison.text)
    for note in comparison.notes:
        print(note)
    if args.record:
        def say_running(cmd: Sequence[str]) -> None:
            print("running " + " ".join(cmd), flush=True)

        for line in record_cases(args.record, args.seed, args.out, comparison.results, ROOT,
                                 args.start, on_start=say_running):
            print(line)
    print("wrote " + ", ".join(str(p) for p in comparison.files))
    return 0


if __name__ == "__main__":
    sys.exit(main())
