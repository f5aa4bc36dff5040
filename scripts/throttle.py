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
the table. Exit status 0, 2 for a bad profile or grid.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lpre_controller.bench.campaign import (  # noqa: E402
    HOLD_FROM_S,
    jsonable,
    scoring_limits,
    source_revision,
)
from lpre_controller.bench.schedule import (  # noqa: E402
    ReferenceGrid,
    ReferenceSchedule,
    ScheduledRun,
    ThrottleProfile,
    default_profile,
    run_scheduled,
)
from lpre_controller.errors import ControllerError  # noqa: E402
from lpre_controller.registry import build_controller  # noqa: E402
from lpre_plant.model.limits import evaluate_limits  # noqa: E402
from lpre_plant.model.nlss import engine_scaling  # noqa: E402
from lpre_plant.model.parameters import build_engine  # noqa: E402
from lpre_plant.model.run_config import RunConfig  # noqa: E402

LABEL = {"ol": "OL (scheduled u_r)", "mpc": "MPC", "pid": "PID", "lqr": "LQR"}
COLOR = {"ol": "0.4", "mpc": "tab:blue", "pid": "tab:orange", "lqr": "tab:green"}
MIXTURE = (5.25, 6.0, 1.0)  # MR_PI, MR_CC, MR_GG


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


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--controllers", nargs="+", choices=tuple(LABEL), default=["mpc", "ol"])
    ap.add_argument("--profile", type=parse_profile, default=None,
                    help="p_CC_r breakpoints t:p,t:p,... (default 3:1,4:0.7,5.2:0.7,5.2:1.2,"
                         "7.2:1.2,7.2:1,8.6:1)")
    ap.add_argument("--t-end", type=float, default=None,
                    help="end of the run [s] (default: the last profile point)")
    ap.add_argument("--rate", type=float, default=0.5, help="setpoint rate limit [1/s]")
    ap.add_argument("--grid-step", type=float, default=0.05, help="grid spacing in p_CC_r")
    ap.add_argument("--mode", choices=("interpolate", "switch"), default="interpolate")
    ap.add_argument("--relin-dp", type=float, default=0.01,
                    help="re-linearise once the reference moved this much in p_CC_r")
    ap.add_argument("--keep-integral", action="store_true",
                    help="carry the MPC's integral state over a re-linearisation")
    ap.add_argument("--seed", type=int, default=-1, help="dispersion seed (-1: nominal)")
    args = ap.parse_args(argv)
    if args.profile is None:
        args.profile = default_profile()
    if args.t_end is None:
        args.t_end = max(args.profile.points[-1][0], 3.0)
    if not args.t_end > 1.5:
        ap.error(f"--t-end must be after 1.5 s, got {args.t_end}")
    if not 0.0 < args.grid_step <= 0.5:
        ap.error(f"--grid-step must lie in (0, 0.5], got {args.grid_step}")
    return args


# --- measures --------------------------------------------------------------------


def _held(t_ctrl: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    return values[np.searchsorted(t_ctrl, t, side="right") - 1]


def analyse(run: ScheduledRun, profile: ThrottleProfile, scaling) -> dict[str, Any]:
    """Plateau static errors and settling, tracking error, constraint margins."""
    t, x = run.t, run.x
    u = _held(run.t_ctrl, run.u_cmd, t)
    rate = np.zeros_like(run.u_cmd)
    rate[1:] = np.diff(run.u_cmd, axis=0) / np.diff(run.t_ctrl)[:, None]
    rep = evaluate_limits(x, u, scaling, scoring_limits(), u_rate=_held(run.t_ctrl, rate, t))
    late = t >= HOLD_FROM_S
    bad = ~rep.ok & late
    mrs = dict(zip(("MR_CC", "MR_GG", "MR_PI"), scaling.mixture_ratios(x), strict=True))
    p_ref = _held(run.t_ctrl, run.p_cc_r, t)
    demand = _held(run.t_ctrl, run.demand, t)
    # tracking is measured once the profile may move and start-up constraints apply
    t_track = max(profile.points[0][0], HOLD_FROM_S)
    after3 = t >= t_track
    plateaus = []
    for t0, t1, p in profile.plateaus():
        t1 = min(t1, float(t[-1]))
        if t1 <= t0:
            continue
        final = (t >= t1 - 0.1) & (t <= t1)
        # when the limited setpoint reached the plateau, then entry into the 1 % band
        reached = t[(t >= t0) & (np.abs(p_ref - p) <= 1e-9)]
        out_band = (t >= t0) & (t <= t1) & (np.abs(x[:, 2] - p) > 0.01 * p)
        settle = None
        if reached.size:
            last_out = t[out_band]
            settle = (float(last_out[-1]) if last_out.size else float(reached[0])) \
                - float(reached[0])
            settle = max(settle, 0.0)
            if last_out.size and last_out[-1] >= t1 - 1e-9:
                settle = None
        errs = {"p_CC": abs(float(np.mean(x[final, 2])) - p) / p * 100.0}
        for name, ref in (("MR_CC", MIXTURE[1]), ("MR_GG", MIXTURE[2]), ("MR_PI", MIXTURE[0])):
            errs[name] = abs(float(np.mean(mrs[name][final])) - ref) / ref * 100.0
        plateaus.append({"t_from_s": t0, "t_to_s": t1, "p_CC_r": p,
                         "setpoint_reached_s": float(reached[0]) if reached.size else None,
                         "settling_after_reached_s": settle, "static_error_pct": errs})
    margins = {n: float(np.min(rep.margin[late, i])) for i, n in enumerate(rep.names)}
    tick = run.config.tick_s
    return {
        "constraints_held_from_1_9_s": not bool(bad.any()),
        "violated": {n: {"worst": float(np.max(rep.violation[late, i])),
                         "time_s": float(np.sum(bad & (rep.violation[:, i] > 0)) * tick)}
                     for i, n in enumerate(rep.names) if np.any(rep.violation[late, i] > 0)},
        "min_margin_from_1_9_s": margins,
        "max_omega_H": float(np.max(x[late, 0])), "max_omega_O": float(np.max(x[late, 1])),
        "tracking_from_s": t_track,
        "tracking_rms": float(np.sqrt(np.mean((x[after3, 2] - p_ref[after3]) ** 2))),
        "tracking_max": float(np.max(np.abs(x[after3, 2] - p_ref[after3]))),
        "demand_max_abs_error": float(np.max(np.abs(x[after3, 2] - demand[after3]))),
        "plateaus": plateaus,
        "relinearisations": int(np.sum(run.relinearised)),
        "failed_steps": int(sum(int(s.status) == 2 for s in run.status)),
        "max_solve_ms": float(max(s.solve_time_ms for s in run.status)),
        "loop_wall_s": run.wall_s,
    }


# --- figures ---------------------------------------------------------------------

def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _profile_line(ax, runs) -> None:
    any_run = next(iter(runs.values()))
    ax.plot(any_run.t_ctrl, any_run.demand, color="k", lw=0.8, ls=":", label="demand")
    ax.plot(any_run.t_ctrl, any_run.p_cc_r, color="k", lw=0.9, label="rate-limited p_CC_r")


def plot_tracking(runs: Mapping[str, ScheduledRun], scaling, path: Path) -> Path:
    lim = scoring_limits()
    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    _profile_line(axes[0], runs)
    for c, r in runs.items():
        axes[0].plot(r.t, r.x[:, 2], color=COLOR[c], lw=1.1, label=LABEL[c])
        mr_cc, mr_gg, mr_pi = scaling.mixture_ratios(r.x)
        for ax, mr in zip(axes[1:], (mr_cc, mr_gg, mr_pi), strict=True):
            ax.plot(r.t, mr, color=COLOR[c], lw=1.0, label=LABEL[c])
    for ax, name, ref, (lo, hi) in zip(axes[1:], ("MR_CC", "MR_GG", "MR_PI"),
                                       (MIXTURE[1], MIXTURE[2], MIXTURE[0]),
                                       (lim.mr_cc, lim.mr_gg, lim.mr_pi), strict=True):
        ax.axhline(ref, color="k", lw=0.8, label="reference")
        ax.axhline(lo, color="r", lw=0.8, ls="--", label="bounds")
        ax.axhline(hi, color="r", lw=0.8, ls="--")
        ax.set_ylim(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo))
        ax.set_ylabel(name)
    axes[0].set_ylabel("p_CC [-]")
    for ax in axes:
        ax.axvline(HOLD_FROM_S, color="0.6", lw=0.8, ls=":")
        ax.axvline(3.0, color="0.6", lw=0.8, ls="-.")
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7, loc="upper right", ncol=3)
    axes[-1].set_xlabel("t [s]  (dotted: 1.9 s, dash-dot: end of start-up, 3 s)")
    fig.suptitle("Throttling after start-up: p_CC and mixture ratios", fontsize=10)
    return _save(fig, path)


def plot_constraints(runs: Mapping[str, ScheduledRun], path: Path) -> Path:
    lim = scoring_limits()
    fig, axes = plt.subplots(3, 1, figsize=(10, 8.5), sharex=True)
    for c, r in runs.items():
        axes[0].plot(r.t, r.x[:, 0], color=COLOR[c], lw=1.1, label=f"{LABEL[c]} omega_H")
        axes[0].plot(r.t, r.x[:, 1], color=COLOR[c], lw=1.1, ls="--",
                     label=f"{LABEL[c]} omega_O")
        axes[1].plot(r.t, r.x[:, 3], color=COLOR[c], lw=1.1, label=f"{LABEL[c]} p_GG")
        axes[1].plot(r.t, r.x[:, 2], color=COLOR[c], lw=1.1, ls="--", label=f"{LABEL[c]} p_CC")
        rate = np.zeros_like(r.u_cmd)
        rate[1:] = np.diff(r.u_cmd, axis=0) / np.diff(r.t_ctrl)[:, None]
        usage = np.max(np.abs(rate) / lim.u_rate_max, axis=1)
        axes[2].plot(r.t_ctrl, usage, color=COLOR[c], lw=0.9, label=LABEL[c])
    axes[0].axhline(lim.omega_max[0], color="r", lw=1.0, ls="--", label="speed bound")
    axes[1].axhline(lim.p_cc_max, color="r", lw=0.8, ls="--", label="p_CC bound")
    axes[1].axhline(lim.p_gg_max, color="m", lw=0.8, ls="--", label="p_GG bound")
    axes[2].axhline(1.0, color="r", lw=1.0, ls="--", label="valve rate limit")
    axes[0].set_ylabel("speed [-]")
    axes[1].set_ylabel("pressure [-]")
    axes[2].set_ylabel("max |du/dt| / limit")
    for ax in axes:
        ax.axvline(HOLD_FROM_S, color="0.6", lw=0.8, ls=":")
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7, loc="lower right", ncol=3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Throttling: speeds, pressures and valve-rate use against their bounds "
                 "(mixture-ratio bounds: throttle_tracking.png)", fontsize=10)
    return _save(fig, path)


def plot_map(runs: Mapping[str, ScheduledRun], grid: ReferenceGrid, path: Path) -> Path:
    """The run in the (p_CC, omega) plane over the grid of equilibria and the bound."""
    lim = scoring_limits()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8), sharey=True)
    for i, (ax, name) in enumerate(zip(axes, ("omega_H", "omega_O"), strict=True)):
        ax.plot(grid.x_r[:, 2], grid.x_r[:, i], "ko-", ms=4, lw=0.8,
                label="preprocessor equilibria (grid)")
        for c, r in runs.items():
            after = r.t >= HOLD_FROM_S
            ax.plot(r.x[after, 2], r.x[after, i], color=COLOR[c], lw=0.9, alpha=0.85,
                    label=f"{LABEL[c]} from {HOLD_FROM_S:g} s")
        ax.axhline(lim.omega_max[i], color="r", lw=1.0, ls="--", label=f"{name} bound")
        ax.set_xlabel("p_CC [-]")
        ax.set_ylabel(f"{name} [-]")
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle("Throttle map: trajectories between operating points of the envelope",
                 fontsize=10)
    return _save(fig, path)


# --- text ------------------------------------------------------------------------


def _f(v: float | None, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def format_report(results: Mapping[str, Mapping[str, Any]], args: argparse.Namespace) -> str:
    pts = ", ".join(f"{t:g}:{p:g}" for t, p in args.profile.points)
    lines = ["# Throttling (scripts/throttle.py)\n",
             f"profile {pts}; rate limit {args.rate:g} /s; grid step {args.grid_step:g}; "
             f"mode {args.mode}; re-linearise every {args.relin_dp:g}; keep integral "
             f"{args.keep_integral}; seed {args.seed}; run 1.5 to {args.t_end:g} s; "
             f"tracking errors from {max(args.profile.points[0][0], HOLD_FROM_S):g} s\n",
             "| controller | constraints held from 1.9 s | min margin (limit) | max omega_H | "
             "max omega_O | p_CC rms / max error to the limited setpoint | re-linearisations | "
             "failed steps | loop wall [s] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for c, a in results.items():
        name, m = min(a["min_margin_from_1_9_s"].items(), key=lambda kv: kv[1])
        lines.append(f"| {LABEL[c]} | {'yes' if a['constraints_held_from_1_9_s'] else 'no'} | "
                     f"{m:.4g} ({name}) | {a['max_omega_H']:.4f} | {a['max_omega_O']:.4f} | "
                     f"{a['tracking_rms']:.4f} / {a['tracking_max']:.4f} | "
                     f"{a['relinearisations']} | {a['failed_steps']} | {a['loop_wall_s']:.1f} |")
    lines += ["", "Plateaus: static errors over the last 0.1 s [%], settling into the 1 % band "
              "after the limited setpoint reached the plateau [s]", "",
              "| controller | plateau | p_CC_r | settling [s] | p_CC | MR_CC | MR_GG | MR_PI |",
              "|---|---|---|---|---|---|---|---|"]
    for c, a in results.items():
        for p in a["plateaus"]:
            e = p["static_error_pct"]
            lines.append(f"| {LABEL[c]} | {p['t_from_s']:g}-{p['t_to_s']:g} s | "
                         f"{p['p_CC_r']:g} | {_f(p['settling_after_reached_s'])} | "
                         f"{e['p_CC']:.3f} | {e['MR_CC']:.3f} | {e['MR_GG']:.3f} | "
                         f"{e['MR_PI']:.3f} |")
    for c, a in results.items():
        for n, v in a["violated"].items():
            lines.append(f"\n{LABEL[c]}: {n} violated after 1.9 s for {v['time_s']:.3f} s, "
                         f"worst excess {v['worst']:.4g}")
    return "\n".join(lines) + "\n"



# --- main ------------------------------------------------------------------------


def build_grid(step: float, profile: ThrottleProfile) -> ReferenceGrid:
    """Preprocessor references every `step` in p_CC_r over the profile's range (and 1.0)."""
    from lpre_preproc.equilibrium import build_preprocessor

    lo, hi = profile.p_range
    lo, hi = min(lo, 1.0), max(hi, 1.0)
    n = max(1, int(math.ceil((hi - lo) / step - 1e-9)))
    values = np.unique(np.round(np.concatenate([np.linspace(lo, hi, n + 1),
                                                [p for _, p in profile.points]]), 10))
    pre = build_preprocessor()
    return ReferenceGrid.from_solver(pre.solve, values, *MIXTURE)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        grid = build_grid(args.grid_step, args.profile)
    except ControllerError as err:
        print(f"throttle.py: {err}", file=sys.stderr)
        return 2
    source = source_revision()  # before the runs: what they are made with
    scaling = engine_scaling(build_engine())
    config = RunConfig(seed=args.seed, t_end_s=args.t_end)
    runs: dict[str, ScheduledRun] = {}
    results: dict[str, dict[str, Any]] = {}
    for c in args.controllers:
        schedule = ReferenceSchedule(grid, args.profile, rate_max_per_s=args.rate,
                                     mode=args.mode, relinearise_dp=args.relin_dp)
        t0 = time.perf_counter()
        try:
            ctrl = build_controller(c)
            runs[c] = run_scheduled(ctrl, schedule, config, keep_integral=args.keep_integral)
        except Exception as err:  # noqa: BLE001 - report a missing controller, go on
            print(f"throttle.py: {LABEL[c]} failed: {type(err).__name__}: {err}",
                  file=sys.stderr)
            continue
        results[c] = analyse(runs[c], args.profile, scaling)
        results[c]["wall_s"] = time.perf_counter() - t0
    if not runs:
        print("throttle.py: no controller ran", file=sys.stderr)
        return 1
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    text = format_report(results, args)
    (out / "throttle.md").write_text(text)
    doc = {"profile": [list(p) for p in args.profile.points], "rate_per_s": args.rate,
           "grid_p_CC_r": grid.p_cc.tolist(), "mode": args.mode, "relin_dp": args.relin_dp,
           "keep_integral": args.keep_integral, "seed": args.seed, "t_end_s": args.t_end,
           "command": "scripts/throttle.py " + " ".join(sys.argv[1:] if argv is None else argv),
           "source": source,
           "results": results}
    (out / "throttle.json").write_text(json.dumps(jsonable(doc), indent=1) + "\n")
    figs = [plot_tracking(runs, scaling, out / "throttle_tracking.png"),
            plot_constraints(runs, out / "throttle_constraints.png"),
            plot_map(runs, grid, out / "throttle_map.png")]
    print(text)
    print("wrote " + ", ".join(str(p) for p in (out / "throttle.md", out / "throttle.json",
                                                *figs)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
