#!/usr/bin/env python3
"""Tune the MPC weights Q, R and the integral gain K_I off line (seed paper Sec. 3.2).

The paper chose the diagonals of Q and R (and K_I) by Kriging-based black-box
optimisation of closed-loop static error and overshoot. Here a Gaussian-process
optimiser (scikit-optimize gp_minimize, expected improvement) searches a few
log-scale multipliers of the default diagonals; each evaluation runs the
in-process closed loop at the nominal, minimum and maximum points and scores

    J = sum over points of [ 3 * static error of p_CC (%)
                             + static errors of the three MRs (%)
                             + 10 * (constraint verification time - 1.9 s)+
                             + (overshoot - open-loop overshoot)+ (% points) ]

(a run that never verifies its constraints scores as 1.1 s late). Every run
starts where the start sequence towards the point's u_r leaves it (as the
open loop it is compared with), so the overshoot past the open loop's is the
controller's own. The best
multipliers are written into the mpc section of config/controller.yaml with
--write. Usage: scripts/tune_mpc.py [--calls N] [--seed S] [--write]
"""

from __future__ import annotations

import argparse
import json
import math
import re
import time

import numpy as np
import yaml

from lpre_controller.bench.closed_loop import run_closed_loop
from lpre_controller.errors import ControllerError, SolverError
from lpre_controller.registry import build_controller, load_tuning, tuning_file
from lpre_plant.evaluation.kpis import compute_kpis
from lpre_plant.model.run_config import RunConfig
from lpre_plant.model.scaling import STATE_NAMES
from lpre_preproc.equilibrium import build_preprocessor

POINTS = {"nominal": (1.0, 5.25, 6.0, 1.0), "minimum": (0.7, 5.25, 6.0, 1.0),
          "maximum": (1.2, 5.25, 6.0, 1.0)}
# Search space: log10 multipliers of (Q speeds, Q pressures, Q flows, R, K_I).
SPACE = [(-3.0, 3.0), (-3.0, 3.0), (-3.0, 3.0), (-3.0, 3.0), (-2.0, 2.0)]
SPEED_IDX = [0, 1]
PRESSURE_IDX = [2, 3, 4, 5]
FLOW_IDX = [6, 7, 8, 9, 10, 11]
TARGET_S = 1.9
DEFAULT_K_I = 300.0  # lpre_controller.settings: K_I when the file leaves it out [1/s]
N_Z_PAPER = 5  # the paper's x_z
P_CC = STATE_NAMES.index("p_CC")


def settings_for(base: dict, z) -> dict:
    s = dict(base)
    q = np.array(base["q_diag"], dtype=float)
    q[SPEED_IDX] *= 10.0 ** z[0]
    q[PRESSURE_IDX] *= 10.0 ** z[1]
    q[FLOW_IDX] *= 10.0 ** z[2]
    s["q_diag"] = [float(v) for v in q]
    s["r_diag"] = [float(v) * 10.0 ** z[3] for v in base["r_diag"]]
    k_i = base.get("k_i_diag_1_s") or [DEFAULT_K_I] * N_Z_PAPER
    s["k_i_diag_1_s"] = [float(v) * 10.0 ** z[4] for v in k_i]
    return s


def kpis_of(kind: str, settings: dict | None, ref, name: str, scaling) -> dict:
    """The run's KPIs, plus its undershoot: the largest dip of p_CC below p_CC_r, % of it."""
    run = run_closed_loop(build_controller(kind, settings), ref.x_r, ref.u_r,
                          RunConfig(start_sections=tuple(ref.u_r)))
    k = compute_kpis(run.t, run.x, run.u_samples, scaling, POINTS[name]).as_dict()
    p_r = POINTS[name][0]
    k["undershoot_pct"] = max(0.0, 100.0 * (p_r - float(run.x[:, P_CC].min())) / p_r)
    return k


def score(settings: dict, refs: dict, scaling, ol_overshoot: dict,
          undershoot_weight: float = 0.0) -> tuple[float, dict]:
    total, parts = 0.0, {}
    for name, ref in refs.items():
        k = kpis_of("mpc", settings, ref, name, scaling)
        err = k["static_error_pct"]
        static = 3.0 * err["p_CC"] + err["MR_CC"] + err["MR_GG"] + err["MR_PI"]
        over = k["overshoot_pct"] or 0.0
        ver = k["constraints_verified_s"]
        late = 1.1 if ver is None else max(0.0, ver - TARGET_S)
        j = (static + 10.0 * late + max(0.0, over - ol_overshoot[name])
             + undershoot_weight * k["undershoot_pct"])
        parts[name] = {"static_sum_pct": static, "overshoot_pct": over, "verified_s": ver,
                       "undershoot_pct": k["undershoot_pct"]}
        total += j
    return total, parts


def write_tuning(settings: dict) -> None:
    """Replace the three tuned fields' values in the mpc section, in place: the
    rest of the file, comments included, stays as it is."""
    path = tuning_file()
    text = path.read_text()
    mpc = text.index("\n    mpc:\n")
    end = re.compile(r"\n    \S").search(text, mpc + 1)  # the next controller's section
    stop = end.start() if end else len(text)
    section = text[mpc:stop]
    for key in ("q_diag", "r_diag", "k_i_diag_1_s"):
        # repr of the rounded float keeps a decimal point (385452.0, not 385452):
        # rcl's parameter-file parser refuses a list mixing integers and doubles
        values = ", ".join(repr(float(f"{float(v):.6g}")) for v in settings[key])
        section, n = re.subn(rf"(\n\s+{key}: )\[[^\]]*\]", rf"\g<1>[{values}]", section)
        if n != 1:
            raise SystemExit(f"{path}: expected one {key} in the mpc section, found {n}")
    new = text[:mpc] + section + text[stop:]
    loaded = yaml.safe_load(new)["lpre_controller"]["ros__parameters"]["mpc"]
    for key in ("q_diag", "r_diag", "k_i_diag_1_s"):  # the file still reads back the same
        if not np.allclose(loaded[key], settings[key], rtol=1e-5):
            raise SystemExit(f"{path}: {key} did not read back as written")
    path.write_text(new)


def main() -> None:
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
    from skopt import gp_minimize

    pre = build_preprocessor()
    refs = {n: pre.solve(sp) for n, sp in POINTS.items()}
    scaling = pre.model.scaling
    base = load_tuning("mpc")
    if args.apply is not None:
        write_tuning(settings_for(base, args.apply))
        print(f"wrote {tuning_file()} with log10 multipliers {args.apply}")
        return
    t0 = time.perf_counter()
    history = []
    ol_overshoot = {n: kpis_of("ol", None, ref, n, scaling)["overshoot_pct"] or 0.0
                    for n, ref in refs.items()}

    def objective(z):
        try:
            j, parts = score(settings_for(base, z), refs, scaling, ol_overshoot,
                             args.undershoot_weight)
        except (ControllerError, SolverError) as err:  # weights the design cannot take
            j, parts = math.inf, {"error": str(err)}
        history.append((list(map(float, z)), j, parts))
        under = "" if "error" in parts else "  undershoot % " + " ".join(
            f"{v['undershoot_pct']:.1f}" for v in parts.values())
        print(f"{len(history):3d}  z = {np.round(z, 3)}  J = {j:.4f}{under}", flush=True)
        return j if math.isfinite(j) else 1e6

    baseline = objective([0.0] * len(SPACE))
    res = gp_minimize(objective, SPACE, n_calls=args.calls, n_initial_points=8,
                      x0=[[0.0] * len(SPACE)], y0=[baseline], acq_func="EI",
                      random_state=args.seed)
    best = settings_for(base, res.x)
    print(f"\nbest J = {res.fun:.4f} (defaults: {baseline:.4f}) at log10 multipliers "
          f"{np.round(res.x, 3)}, {time.perf_counter() - t0:.0f} s")
    print(json.dumps({k: best[k] for k in ("q_diag", "r_diag", "k_i_diag_1_s")}, indent=1))
    if args.write and res.fun < baseline:
        write_tuning(best)
        print(f"wrote {tuning_file()}")


if __name__ == "__main__":
    main()
