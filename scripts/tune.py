#!/usr/bin/env python3
"""Tune a controller of the registry (mpc, pid, lqr) off line (seed paper Sec. 3.2).

A Gaussian-process optimiser (scikit-optimize gp_minimize, expected
improvement) searches log10 multipliers of the controller's values in
config/controller.yaml (its space: `lpre_controller.bench.tuning.SPACES`);
each evaluation runs the in-process closed loop at the nominal, minimum and
maximum points and scores static errors, constraint verification time and
overshoot past the open loop's (the score J is in
`lpre_controller.bench.tuning`, which does the search; the same J, seeds and
number of calls for every controller). The best multipliers are written into
the controller's section of config/controller.yaml with --write.
Usage: scripts/tune.py --controller {mpc,pid,lqr} [--calls N] [--seed S] [--write]
"""

from __future__ import annotations

import json
import sys

import numpy as np

from lpre_controller.bench.tuning import (
    Evaluation,
    search_space,
    search_weights,
    settings_for,
    write_tuning,
)
from lpre_controller.errors import ControllerError
from lpre_controller.registry import load_tuning, tuning_file
from lpre_plant.cli import arg_types


def print_evaluation(e: Evaluation) -> None:
    under = "" if "error" in e.parts else "  undershoot % " + " ".join(
        f"{v['undershoot_pct']:.1f}" for v in e.parts.values())
    print(f"{e.number:3d}  z = {np.round(e.z, 3)}  J = {e.j:.4f}{under}", flush=True)


def main() -> int:
    ap = arg_types.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="mpc", help="mpc, pid or lqr (default mpc)")
    ap.add_argument("--calls", type=arg_types.int64, default=30, help="closed-loop evaluations")
    ap.add_argument("--seed", type=arg_types.int64, default=0, help="optimiser seed")
    ap.add_argument("--write", action="store_true", help="write the best into controller.yaml")
    ap.add_argument("--undershoot-weight", type=arg_types.finite_float, default=0.0,
                    help="J adds this times the p_CC undershoot (%%) at each point "
                         "(default 0: the paper's static error and overshoot only)")
    ap.add_argument("--apply", type=arg_types.finite_float, nargs="+", metavar="Z", default=None,
                    help="skip the search: write these log10 multipliers (from a logged run)")
    args = ap.parse_args()
    kind = args.controller
    try:
        space = search_space(kind)
    except ControllerError as err:
        print(err, file=sys.stderr)
        return 2
    try:
        if args.apply is not None:
            write_tuning(kind, settings_for(kind, load_tuning(kind), args.apply))
            print(f"wrote the {kind} section of {tuning_file()} with log10 multipliers "
                  f"{args.apply}")
            return 0
        print(f"{kind}: log10 multipliers of {', '.join(space.names)}", flush=True)
        res = search_weights(kind, args.calls, args.seed, args.undershoot_weight,
                             print_evaluation)
        print(f"\nbest J = {res.best_j:.4f} (file's values: {res.baseline_j:.4f}) at log10 "
              f"multipliers {np.round(res.best_z, 3)}, {res.wall_s:.0f} s")
        print(json.dumps({k: res.best_settings[k] for k in space.keys}, indent=1))
        if args.write and res.best_j < res.baseline_j:
            write_tuning(kind, res.best_settings)
            print(f"wrote the {kind} section of {tuning_file()}")
    except ControllerError as err:
        print(err, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
