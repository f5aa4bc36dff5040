#!/usr/bin/env python3
"""Throttling after start-up (beyond the seed paper): scripts/throttle.py --out DIR.

The engine starts up to the nominal point (1.5 s to 3 s, as in the paper),
then follows a throttle profile of p_CC_r, by default 1.0 -> ramp to 0.7 ->
step to 1.2 -> step to 1.0 (`reference_schedule.default_profile`, to 8.6 s).
The demand goes through a rate limiter (--rate, p_CC_r per second) and the
reference of the limited setpoint is interpolated in p_CC_r between
preprocessor references solved on a grid (--grid-step, at MR_PI 5.25,
MR_CC 6, MR_GG 1) or taken at the nearest node (--mode switch). The MPC is
re-linearised at the scheduled reference whenever it has moved by --relin-dp;
the open loop (ol) holds the scheduled u_r, i.e. the preprocessor's command.

Writes DIR/throttle.md and DIR/throttle.json (per plateau: static errors,
settling; over the run: tracking error, constraint margins, re-linearisations),
and DIR/throttle_tracking.png, DIR/throttle_constraints.png and
DIR/throttle_map.png (the run drawn over the grid of equilibria), and prints
the table. Exit status 0, 2 for a bad profile or grid. The work is
`lpre_controller.bench.throttle_study`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from lpre_controller.bench.operating_points import RUN_START_S
from lpre_controller.bench.schedule import ThrottleProfile, default_profile
from lpre_controller.bench.throttle_study import LABEL, ThrottleStudy, run_throttle_study
from lpre_controller.errors import ControllerError
from lpre_plant.cli import arg_types


def parse_profile(text: str) -> ThrottleProfile:
    """'t:p,t:p,...' -> ThrottleProfile (a repeated time is a step)."""
    try:
        pts = [tuple(float(v) for v in item.split(":")) for item in text.split(",")]
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"profile must be t:p,t:p,... ({err})") from None
    if any(len(p) != 2 for p in pts):
        raise argparse.ArgumentTypeError("profile must be t:p,t:p,... pairs")
    try:
        return ThrottleProfile(tuple(pts))  # type: ignore[arg-type]
    except ControllerError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def parse_args(argv: Sequence[str] | None = None) -> tuple[ThrottleStudy, Path]:
    ap = arg_types.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--controllers", nargs="+", choices=tuple(LABEL), default=["mpc", "ol"])
    ap.add_argument("--profile", type=parse_profile, default=None,
                    help="p_CC_r breakpoints t:p,t:p,... (default 3:1,4:0.7,5.2:0.7,5.2:1.2,"
                         "7.2:1.2,7.2:1,8.6:1)")
    ap.add_argument("--t-end", type=arg_types.finite_float, default=None,
                    help="end of the run [s] (default: the last profile point)")
    ap.add_argument("--rate", type=arg_types.finite_float, default=0.5,
                    help="setpoint rate limit [1/s]")
    ap.add_argument("--grid-step", type=arg_types.finite_float, default=0.05,
                    help="grid spacing in p_CC_r")
    ap.add_argument("--mode", choices=("interpolate", "switch"), default="interpolate")
    ap.add_argument("--relin-dp", type=arg_types.finite_float, default=0.01,
                    help="re-linearise once the reference moved this much in p_CC_r")
    ap.add_argument("--keep-integral", action="store_true",
                    help="carry the MPC's integral state over a re-linearisation")
    ap.add_argument("--seed", type=arg_types.int64, default=-1,
                    help="dispersion seed (-1: nominal)")
    args = ap.parse_args(argv)
    study = ThrottleStudy(
        controllers=tuple(args.controllers),
        profile=default_profile() if args.profile is None else args.profile,
        t_end_s=args.t_end, rate_per_s=args.rate, grid_step=args.grid_step, mode=args.mode,
        relin_dp=args.relin_dp, keep_integral=args.keep_integral, seed=args.seed)
    if not study.run_end_s > RUN_START_S:
        ap.error(f"--t-end must be after {RUN_START_S:g} s, got {study.run_end_s}")
    if not 0.0 < args.grid_step <= 0.5:
        ap.error(f"--grid-step must lie in (0, 0.5], got {args.grid_step}")
    return study, args.out


def main(argv: Sequence[str] | None = None) -> int:
    study, out = parse_args(argv)
    command = "scripts/throttle.py " + " ".join(sys.argv[1:] if argv is None else argv)
    try:
        outcome = run_throttle_study(study, out, command)
    except ControllerError as err:
        print(f"throttle.py: {err}", file=sys.stderr)
        return 2
    for line in outcome.failures:
        print(f"throttle.py: {line}", file=sys.stderr)
    if not outcome.files:
        print("throttle.py: no controller ran", file=sys.stderr)
        return 1
    print(outcome.text)
    print("wrote " + ", ".join(str(p) for p in outcome.files))
    return 0


if __name__ == "__main__":
    sys.exit(main())
