#!/usr/bin/env python3
"""The seed paper's comparison (Table 1, Figs. 3-5) on this bench: scripts/compare.py --out DIR.

Open loop against MPC at the nominal (p_CC_r = 1), minimum (0.7) and maximum
(1.2) points with MR_PI_r = 5.25, MR_CC_r = 6, MR_GG_r = 1, plus PID and LQR
columns, each an in-process closed loop of the continuous phase 1.5 s to 3 s
(`lpre_controller.bench.campaign.run_one`, scored like scripts/report.py scores a
recording). The open loop holds the preprocessor's u_r: the engine's nominal
command u = 1 at the nominal point, the preprocessor's command elsewhere
(seed paper Sec. 4.1). A controller that cannot be built is reported as
missing in the table instead of ending the script.

Writes DIR/table.md (ours, and ours next to the paper's Table 1), DIR/table.csv
(one row per point, controller and indicator, with the paper's value where it
has one), DIR/kpis.json and the figures DIR/p_cc_tracking.png,
DIR/mixture_ratios_nominal.png and DIR/speeds_maximum.png, and prints the
table and the issue's targets as measured. --record C:POINT ... (or --record
all) re-runs cases in the full ROS graph (scripts/sil.py) into DIR/record/,
each recorded to MCAP and scored by scripts/report.py, and prints how far the
recorded KPIs are from the in-process ones.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from lpre_controller.bench.campaign import (  # noqa: E402
    HOLD_FROM_S,
    START_MODES,
    RunResult,
    RunSpec,
    jsonable,
    make_executor,
    run_campaign,
    source_revision,
)
from lpre_controller.errors import ControllerError  # noqa: E402
from lpre_plant.model.limits import nominal_limits  # noqa: E402
from lpre_plant.model.nlss import engine_scaling  # noqa: E402
from lpre_plant.model.parameters import build_engine  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
POINTS: Mapping[str, tuple[float, float, float, float]] = {
    "nominal": (1.0, 5.25, 6.0, 1.0),
    "minimum": (0.7, 5.25, 6.0, 1.0),
    "maximum": (1.2, 5.25, 6.0, 1.0),
}
CONTROLLERS = ("ol", "mpc", "pid", "lqr")
LABEL = {"ol": "OL", "mpc": "MPC", "pid": "PID", "lqr": "LQR"}

#: Seed paper Table 1 (OL and CL = its MPC), by indicator key, point and OL/CL.
PAPER_TABLE1: Mapping[str, Mapping[str, tuple[float, float]]] = {
    "settling_time_s": {"nominal": (2.8, 2.51), "minimum": (2.67, 2.55),
                        "maximum": (2.69, 2.53)},
    "overshoot_pct": {"nominal": (6.31, 5.04), "minimum": (15.1, 11.46),
                      "maximum": (3.34, 4.04)},
    "constraints_verified_s": {"nominal": (1.81, 1.8), "minimum": (1.83, 1.76),
                               "maximum": (1.77, 1.81)},
    "static_error_pct.p_CC": {"nominal": (0.25, 0.26), "minimum": (2.8, 0.26),
                              "maximum": (0.34, 0.67)},
    "static_error_pct.MR_CC": {"nominal": (0.17, 0.01), "minimum": (2.58, 1.38),
                               "maximum": (3.18, 1.37)},
    "static_error_pct.MR_GG": {"nominal": (1.39, 0.05), "minimum": (1.31, 0.69),
                               "maximum": (1.23, 0.59)},
    "static_error_pct.MR_PI": {"nominal": (1.43, 0.3), "minimum": (2.84, 0.85),
                               "maximum": (3.41, 1.64)},
}

#: (key, row label, format, text when undefined) in the order of Table 1, then extras.
ROWS: tuple[tuple[str, str, str, str], ...] = (
    ("settling_time_s", "settling time (99 %) [s]", ".3f", "not settled"),
    ("overshoot_pct", "overshoot in p_CC [%]", ".2f", "-"),
    ("constraints_verified_s", "constraints verification [s]", ".3f", "violated at end"),
    ("static_error_pct.p_CC", "p_CC static error [%]", ".3f", "undefined"),
    ("static_error_pct.MR_CC", "MR_CC static error [%]", ".3f", "undefined"),
    ("static_error_pct.MR_GG", "MR_GG static error [%]", ".3f", "undefined"),
    ("static_error_pct.MR_PI", "MR_PI static error [%]", ".3f", "undefined"),
    ("settling_time_final_value_s", "settling time to final value (99 %) [s]", ".3f",
     "not settled"),
    ("max_omega_H", "max omega_H [-] (bound 1.13)", ".4f", "-"),
    ("max_omega_O", "max omega_O [-] (bound 1.13)", ".4f", "-"),
    ("holds", f"every constraint held from {HOLD_FROM_S:g} s", "", "-"),
)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--seed", type=int, default=-1,
                    help="dispersion seed of every case (default -1: the nominal engine)")
    ap.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    ap.add_argument("--workers", type=int, default=None,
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
        args.record = [f"{c}:{p}" for p in POINTS for c in args.controllers]
    for item in args.record:
        c, _, p = item.partition(":")
        if c not in CONTROLLERS or p not in POINTS:
            ap.error(f"--record expects CONTROLLER:POINT with a controller in "
                     f"{', '.join(CONTROLLERS)} and a point in {', '.join(POINTS)}, got {item!r}")
    return args


# --- values ----------------------------------------------------------------------


def kpi_value(result: RunResult | None, key: str) -> Any:
    if result is None or result.kpis is None:
        return None
    if key == "holds":
        return result.holds
    if key.startswith("static_error_pct."):
        return result.kpis["static_error_pct"][key.split(".", 1)[1]]
    return result.kpis[key]


def cell(result: RunResult | None, key: str, spec: str, undefined: str) -> str:
    if result is None:
        return "not run"
    if result.kpis is None:
        return "missing"
    v = kpi_value(result, key)
    if key == "holds":
        return "yes" if v else "no"
    if key == "constraints_verified_s" and result.kpis["constraints_always_held"]:
        return f"{v:{spec}} (always)"
    return undefined if v is None else format(v, spec)


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def our_table(results: Mapping[tuple[str, str], RunResult], controllers: Sequence[str]) -> str:
    header = ["indicator"] + [f"{p} {LABEL[c]}" for p in POINTS for c in controllers]
    rows = [[label] + [cell(results.get((p, c)), key, spec, und) for p in POINTS
                       for c in controllers]
            for key, label, spec, und in ROWS]
    return markdown_table(header, rows)


def paper_table(results: Mapping[tuple[str, str], RunResult]) -> str:
    """Ours next to the paper's, value by value: OL and MPC (the paper's CL)."""
    header = ["indicator"]
    for p in POINTS:
        header += [f"{p} OL paper", f"{p} OL ours", f"{p} MPC paper", f"{p} MPC ours"]
    rows = []
    for key, label, spec, und in ROWS:
        if key not in PAPER_TABLE1:
            continue
        row = [label]
        for p in POINTS:
            ol, cl = PAPER_TABLE1[key][p]
            row += [f"{ol:g}", cell(results.get((p, "ol")), key, spec, und),
                    f"{cl:g}", cell(results.get((p, "mpc")), key, spec, und)]
        rows.append(row)
    return markdown_table(header, rows)


def targets(results: Mapping[tuple[str, str], RunResult]) -> list[tuple[str, str, str]]:
    """The issue's targets on our plant, each as (target, measured, met)."""
    out = []
    for p in POINTS:
        mpc, ol = results.get((p, "mpc")), results.get((p, "ol"))
        if mpc is None or mpc.kpis is None:
            out.append((f"MPC at {p}", "MPC missing", "no"))
            continue
        e = mpc.kpis["static_error_pct"]
        pcc = e["p_CC"]
        out.append((f"{p}: MPC p_CC static error <= 0.1 %", f"{pcc:.3f} %",
                    "yes" if pcc is not None and pcc <= 0.1 else "no"))
        mrs = {k: e[k] for k in ("MR_CC", "MR_GG", "MR_PI")}
        worst_mr = max(mrs, key=lambda k: math.inf if mrs[k] is None else mrs[k])
        ok = all(v is not None and v <= 0.3 for v in mrs.values())
        out.append((f"{p}: MPC MR static errors <= 0.3 %",
                    ", ".join(f"{k} {_f(v)}" for k, v in mrs.items()) + f" (worst {worst_mr})",
                    "yes" if ok else "no"))
        if ol is not None and ol.kpis is not None:
            o_m, o_o = mpc.kpis["overshoot_pct"], ol.kpis["overshoot_pct"]
            out.append((f"{p}: MPC overshoot <= OL overshoot", f"{o_m:.2f} % vs {o_o:.2f} %",
                        "yes" if o_m <= o_o + 1e-9 else "no"))
        out.append((f"{p}: MPC holds every constraint from {HOLD_FROM_S:g} s",
                    f"verified from {_f(mpc.kpis['constraints_verified_s'], '.3f')} s",
                    "yes" if mpc.holds else "no"))
    return out


def _f(v: float | None, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def write_csv(path: Path, results: Mapping[tuple[str, str], RunResult],
              controllers: Sequence[str]) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["point", "p_CC_r", "controller", "indicator", "value", "paper_value",
                    "status"])
        for p, sp in POINTS.items():
            for c in controllers:
                r = results.get((p, c))
                status = "missing" if r is None or r.kpis is None else "ok"
                for key, _, _, _ in ROWS:
                    v = kpi_value(r, key)
                    paper = PAPER_TABLE1.get(key, {}).get(p)
                    pv = "" if paper is None or c not in ("ol", "mpc") else \
                        paper[0 if c == "ol" else 1]
                    w.writerow([p, sp[0], c, key, "" if v is None else v, pv, status])
    return path


# --- figures ---------------------------------------------------------------------

def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

_STYLE = {"ol": ("0.35", "--"), "mpc": ("tab:blue", "-"), "pid": ("tab:orange", "-"),
          "lqr": ("tab:green", "-")}


def _trace(r: RunResult | None):
    return None if r is None or r.trace is None else r.trace


def plot_p_cc(results, path: Path) -> Path:
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), sharex=True)
    for ax, (p, sp) in zip(axes, POINTS.items(), strict=True):
        ref = sp[0]
        ax.axhspan(0.99 * ref, 1.01 * ref, color="g", alpha=0.12, label="+-1 % band")
        ax.axhline(ref, color="k", lw=0.8, label="p_CC_r")
        for c in ("ol", "mpc"):
            tr = _trace(results.get((p, c)))
            if tr is None:
                continue
            color, ls = _STYLE[c]
            ax.plot(tr["t"], tr["x"][:, 2], color=color, ls=ls, lw=1.2, label=LABEL[c])
        ax.axvline(HOLD_FROM_S, color="0.6", lw=0.8, ls=":")
        ax.set_title(f"{p}: p_CC_r = {ref:g}", fontsize=10)
        ax.set_xlabel("t [s]")
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=8, loc="lower right")
    axes[0].set_ylabel("p_CC [-]")
    fig.suptitle("p_CC tracking, MPC and open loop (seed paper Fig. 3)", fontsize=10)
    return _save(fig, path)


def plot_mixture_ratios(results, path: Path) -> Path:
    lim = nominal_limits()
    sc = engine_scaling(build_engine())
    sp = POINTS["nominal"]
    refs = {"MR_CC": sp[2], "MR_GG": sp[3], "MR_PI": sp[1]}
    bounds = {"MR_CC": lim.mr_cc, "MR_GG": lim.mr_gg, "MR_PI": lim.mr_pi}
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    for c in ("ol", "mpc"):
        tr = _trace(results.get(("nominal", c)))
        if tr is None:
            continue
        mrs = dict(zip(("MR_CC", "MR_GG", "MR_PI"), sc.mixture_ratios(tr["x"]), strict=True))
        color, ls = _STYLE[c]
        for ax, mr in zip(axes, mrs.values(), strict=True):
            ax.plot(tr["t"], mr, color=color, ls=ls, lw=1.2 if c == "mpc" else 0.9,
                    label=LABEL[c])
    for ax, name in zip(axes, refs, strict=True):
        lo, hi = bounds[name]
        ax.axhline(refs[name], color="k", lw=0.8, label="reference")
        ax.axhline(lo, color="r", lw=0.8, ls="--", label="bounds")
        ax.axhline(hi, color="r", lw=0.8, ls="--")
        ax.axvline(HOLD_FROM_S, color="0.6", lw=0.8, ls=":")
        ax.set_ylim(lo - 0.25 * (hi - lo), hi + 0.25 * (hi - lo))
        ax.set_ylabel(name)
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7, loc="upper right", ncol=4)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Mixture ratios at the nominal point, MPC (open loop dashed; seed paper "
                 "Fig. 4)", fontsize=10)
    return _save(fig, path)


def plot_speeds(results, path: Path) -> Path:
    lim = nominal_limits()
    fig, axes = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, ("omega_H", "omega_O"), strict=True)):
        for c in ("mpc", "pid", "lqr"):
            r = results.get(("maximum", c))
            tr = _trace(r)
            if tr is None:
                ax.plot([], [], color=_STYLE[c][0], label=f"{LABEL[c]} (missing)")
                continue
            color, ls = _STYLE[c]
            ax.plot(tr["t"], tr["x"][:, i], color=color, ls=ls, lw=1.2, label=LABEL[c])
        ax.axhline(lim.omega_max[i], color="r", lw=1.0, ls="--", label=f"{name} bound")
        ax.axvline(HOLD_FROM_S, color="0.6", lw=0.8, ls=":")
        ax.set_ylabel(f"{name} [-]")
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=8, loc="lower right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("Turbopump speeds at p_CC_r = 1.2 with MPC, PID and LQR (seed paper Fig. 5)",
                 fontsize=10)
    return _save(fig, path)


# --- ROS graph re-runs -----------------------------------------------------------


def record_cases(cases: Sequence[str], seed: int, out: Path,
                 results: Mapping[tuple[str, str], RunResult],
                 start: str = "reference") -> list[str]:
    """Run each C:POINT through scripts/sil.py; lines comparing its KPIs with ours."""
    lines = []
    for item in cases:
        c, _, p = item.partition(":")
        run_dir = out / "record" / f"{c}_{p}"
        cmd = [sys.executable, str(ROOT / "scripts" / "sil.py"), "--controller", c,
               "--point", p, "--seed", str(seed), "--start", start, "--out", str(run_dir)]
        print("running " + " ".join(cmd[1:]), flush=True)
        proc = subprocess.run(cmd, cwd=ROOT, check=False)
        kpis_path = run_dir / "kpis.json"
        if proc.returncode != 0 or not kpis_path.exists():
            lines.append(f"{item}: sil.py failed (exit {proc.returncode}); see {run_dir}/logs")
            continue
        rec = json.loads(kpis_path.read_text())
        ours = results.get((p, c))
        if ours is None or ours.kpis is None:
            lines.append(f"{item}: recorded, no in-process result to compare")
            continue
        diffs = []
        for key, *_ in ROWS[:7]:
            a = kpi_value(ours, key)
            b = rec["static_error_pct"][key.split(".")[1]] if key.startswith("static") \
                else rec.get(key)
            if a is None and b is None:
                diffs.append(f"{key} undefined in both")
            elif a is None or b is None:
                diffs.append(f"{key} {a} vs {b}")
            else:
                diffs.append(f"{key} {abs(a - b):.2g}")
        lines.append(f"{item}: |recorded - in-process|: " + ", ".join(diffs))
    return lines


# --- main ------------------------------------------------------------------------


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    specs = [RunSpec(controller=c, setpoint=sp, seed=args.seed, keep_trace=True,
                     start=args.start)
             for p, sp in POINTS.items() for c in args.controllers]
    keys = [(p, c) for p in POINTS for c in args.controllers]
    try:
        executor = make_executor("serial" if args.serial else "process", workers=args.workers)
    except ControllerError as err:
        print(f"compare.py: {err}", file=sys.stderr)
        return 2
    src = source_revision()  # before the runs: what they are made with
    with executor:
        ordered = run_campaign(specs, executor)
    results = dict(zip(keys, ordered, strict=True))
    for (p, c), r in results.items():
        if not r.ok:
            first = (r.error or "").splitlines()[0]
            print(f"compare.py: {LABEL[c]} at {p} is missing: {first}", file=sys.stderr)

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    ours = our_table(results, args.controllers)
    side = paper_table(results)
    met = targets(results)
    met_md = markdown_table(["target", "measured", "met"], [list(t) for t in met])
    seed_text = "the nominal engine" if args.seed < 0 else f"dispersion seed {args.seed}"
    made_with = (f"commit {src['commit'][:10]}"
                 + (f" with uncommitted {', '.join(src['uncommitted'])}"
                    if src["uncommitted"] else "")) if src else "an unknown revision"
    text = (f"# Comparison (scripts/compare.py, in-process runs, {seed_text})\n\n"
            f"Made with {made_with}.\n\n"
            f"## Ours: every controller\n\n{ours}\n\n"
            f"## Ours next to the seed paper's Table 1\n\n{side}\n\n"
            f"## Targets of issue #7, as measured\n\n{met_md}\n")
    (out / "table.md").write_text(text)
    write_csv(out / "table.csv", results, args.controllers)
    kpis_doc = {f"{p}/{c}": r.to_dict() for (p, c), r in results.items()}
    (out / "kpis.json").write_text(json.dumps(jsonable(kpis_doc), indent=1) + "\n")
    figs = [plot_p_cc(results, out / "p_cc_tracking.png"),
            plot_mixture_ratios(results, out / "mixture_ratios_nominal.png"),
            plot_speeds(results, out / "speeds_maximum.png")]
    print(text)
    solver = {f"{p} {LABEL[c]}": r.solver for (p, c), r in results.items() if r.ok}
    for name, s in solver.items():
        if s.get("failed") or s.get("fallbacks"):
            print(f"note: {name}: {s['failed']} failed and {s['fallbacks']} fallback steps")
    if args.record:
        for line in record_cases(args.record, args.seed, out, results, args.start):
            print(line)
    print("wrote " + ", ".join(str(p) for p in (out / "table.md", out / "table.csv",
                                                out / "kpis.json", *figs)))
    return 0



if __name__ == "__main__":
    sys.exit(main())
