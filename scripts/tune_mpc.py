#!/usr/bin/env python3
"""Tune the MPC weights Q, R and the integral gain K_I off line (seed paper Sec. 3.2).

A Gaussian-process optimiser (scikit-optimize gp_minimize, expected
improvement) searches log10 multipliers of the diagonals in
config/controller.yaml; each evaluation runs the in-process closed loop at the
nominal, minimum and maximum points and scores static errors, constraint
verification time and overshoot past the open loop's (the score J is in
`lpre_controller.bench.tuning`, which does the search). The best multipliers
are written into the mpc section of config/controller.yaml with --write.
Usage: scripts/tune_mpc.py [--calls N] [--seed S] [--write]
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from lpre_controller.bench.tuning import (
    SPACE,
    TUNED_KEYS,
    Evaluation,
    search_weights,
    settings_for,
    write_tuning,
)
from lpre_controller.errors import ControllerError
from lpre_controller.registry import load_tuning, tuning_file


def print_evaluation(e: Evaluation) -> None:
    under = "" if "error" in e.parts else "  undershoot % " + " ".join(
        f"{v['undershoot_pct']:.1f}" for v in e.parts.values())
    print(f"{e.number:3d}  z = {np.round(e.z, 3)}  J = {e.j:.4f}{under}", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=30, help="closed-loop evaluations")
    ap.add_argument("--seed", type=int, default=0, help="optimiser seed")
    ap.add_argument("--write", action="store_true", help="write the best into controller.yaml")
    ap.add_argument("--undershoot-weight", type=float, default=0.0,
                    help="J adds this times the p_CC undershoot (%%) at each point "
                         "(default 0: the paper's static error and overshoot only)")
    ap.add_argument("--apply", type=float, nargs=len(SPACE), metavar="Z", default=None,
                    help="skip the search: write these log10 multipliers (from a logged run)")
    args = ap.parse_args()
    try:
        if args.apply is not None:
            write_tuning(settings_for(load_tuning("mpc"), args.apply))
            print(f"wrote {tuning_file()} with log10 multipliers {args.apply}")
            return 0
        res = search_weights(args.calls, args.seed, args.undershoot_weight, print_evaluation)
        print(f"\nbest J = {res.best_j:.4f} (defaults: {res.baseline_j:.4f}) at log10 "
              f"multipliers {np.round(res.best_z, 3)}, {res.wall_s:.0f} s")
        print(json.dumps({k: res.best_settings[k] for k in TUNED_KEYS}, indent=1))
        if args.write and res.best_j < res.baseline_j:
            write_tuning(res.best_settings)
            print(f"wrote {tuning_file()}")
    except ControllerError as err:
        print(err, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
