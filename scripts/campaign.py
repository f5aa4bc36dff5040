#!/usr/bin/env python3
"""Robustness campaign: N dispersed closed-loop runs, their summary and histograms.

    scripts/campaign.py -n 100 --controller mpc --out runs/campaign_mpc
    scripts/campaign.py -n 100 --controller mpc --out DIR --scheduler tcp://10.0.0.5:8786

Run i uses seed seed0 + i: `lpre_plant.model.start_sequence.draw_dispersion(seed)`
perturbs the sequence timing, the starter and plant parameters, so each run
starts the continuous phase from its own state on its own plant. Every run is
an in-process closed loop (`lpre_controller.bench.campaign.run_one`), several at
once: a local process pool by default (--workers, default all cores), or the
Dask cluster whose scheduler is --scheduler. Writes DIR/summary.json (with
`constraint_hold_rate`, the share of runs holding every constraint from
1.9 s to the end), DIR/runs.json (every run's KPIs), DIR/histograms.png and
DIR/envelope.png, and prints the scripts/sil.py command that re-runs each of
the worst runs in the full ROS graph. Exit status 0, 2 for bad arguments or
an unreachable scheduler, 1 when some run raised.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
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
    NOMINAL_SETPOINT,
    START_MODES,
    RunResult,
    campaign_specs,
    jsonable,
    make_executor,
    run_campaign,
    source_revision,
    summarise,
)
from lpre_controller.errors import ControllerError  # noqa: E402
from lpre_plant.model.limits import nominal_limits  # noqa: E402

CONTROLLERS = ("mpc", "pid", "lqr", "ol")


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, required=True, help="number of runs")
    ap.add_argument("--controller", choices=CONTROLLERS, required=True)
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--scheduler", default=None,
                    help="Dask scheduler address (tcp://host:port); default: local processes")
    ap.add_argument("--local-cluster", type=int, default=None, metavar="K",
                    help="start a Dask LocalCluster of K worker processes on 127.0.0.1 and "
                         "run on it (what --scheduler does, on this machine)")
    ap.add_argument("--scheduler-timeout", type=float, default=30.0,
                    help="seconds to wait for the Dask scheduler")
    ap.add_argument("--workers", type=int, default=None,
                    help="local worker processes (default: all cores); ignored with --scheduler")
    ap.add_argument("--serial", action="store_true", help="run in this process, one by one")
    ap.add_argument("--seed0", type=int, default=0, help="seed of the first run")
    ap.add_argument("--setpoint", type=float, nargs=4, default=NOMINAL_SETPOINT,
                    metavar=("P_CC", "MR_PI", "MR_CC", "MR_GG"))
    ap.add_argument("--t-end", type=float, default=3.0, help="end of each run [s]")
    ap.add_argument("--start", choices=START_MODES, default="reference",
                    help="start sequence towards the setpoint's u_r (default) or u = 1")
    ap.add_argument("--worst", type=int, default=5, help="worst runs listed")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error(f"-n must be at least 1, got {args.n}")
    if args.workers is not None and args.workers < 1:
        ap.error(f"--workers must be at least 1, got {args.workers}")
    if args.seed0 < 0:
        ap.error(f"--seed0 must be >= 0, got {args.seed0}")
    if not 1.5 < args.t_end <= 10.0:
        ap.error(f"--t-end must lie in (1.5, 10] s, got {args.t_end}")
    if sum(bool(v) for v in (args.serial, args.scheduler, args.local_cluster)) > 1:
        ap.error("--serial, --scheduler and --local-cluster exclude each other")
    if args.local_cluster is not None and args.local_cluster < 1:
        ap.error(f"--local-cluster must be at least 1, got {args.local_cluster}")
    return args


# --- figures ---------------------------------------------------------------------

def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

_HIST = (
    ("constraints_verified_s", "constraints verified from [s]"),
    ("settling_time_s", "settling time (1 % of p_CC_r) [s]"),
    ("overshoot_pct", "overshoot in p_CC [%]"),
    ("max_omega_H", "max omega_H [-]"),
    ("static_error_pct.p_CC", "p_CC static error [%]"),
    ("static_error_pct.MR_CC", "MR_CC static error [%]"),
    ("static_error_pct.MR_GG", "MR_GG static error [%]"),
    ("static_error_pct.MR_PI", "MR_PI static error [%]"),
    ("max_omega_O", "max omega_O [-]"),
)


def _values(results: Sequence[RunResult], key: str) -> tuple[np.ndarray, int]:
    vals = []
    for r in results:
        if r.kpis is None:
            continue
        v = (r.kpis["static_error_pct"][key.split(".", 1)[1]] if key.startswith("static_")
             else r.kpis[key])
        vals.append(v)
    defined = np.array([v for v in vals if v is not None], dtype=float)
    return defined, len(vals) - defined.size


def plot_histograms(results: Sequence[RunResult], title: str, path: Path,
                    hold_from_s: float) -> Path:
    fig, axes = plt.subplots(3, 3, figsize=(11, 8.5))
    omega_max = nominal_limits().omega_max
    for ax, (key, label) in zip(axes.ravel(), _HIST, strict=True):
        v, undefined = _values(results, key)
        if v.size:
            ax.hist(v, bins=min(30, max(5, v.size // 3)), color="tab:blue", alpha=0.8)
        if key == "constraints_verified_s":
            ax.axvline(hold_from_s, color="r", lw=1.0, ls="--", label=f"{hold_from_s:g} s")
            ax.legend(fontsize=7)
        elif key == "max_omega_H":
            ax.axvline(omega_max[0], color="r", lw=1.0, ls="--", label="bound")
            ax.legend(fontsize=7)
        elif key == "max_omega_O":
            ax.axvline(omega_max[1], color="r", lw=1.0, ls="--", label="bound")
            ax.legend(fontsize=7)
        note = f" ({undefined} undefined)" if undefined else ""
        ax.set_title(label + note, fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(True, lw=0.3)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def plot_envelope(results: Sequence[RunResult], setpoint: Sequence[float], title: str,
                  path: Path, hold_from_s: float) -> Path:
    """Every run's p_CC, speeds and mixture ratios (10 ms samples) over their bounds."""
    lim = nominal_limits()
    panels = (("p_CC", "p_CC [-]", None, setpoint[0]),
              ("omega_H", "omega_H [-]", (None, lim.omega_max[0]), None),
              ("omega_O", "omega_O [-]", (None, lim.omega_max[1]), None),
              ("MR_CC", "MR_CC", lim.mr_cc, setpoint[2]),
              ("MR_GG", "MR_GG", lim.mr_gg, setpoint[3]),
              ("MR_PI", "MR_PI", lim.mr_pi, setpoint[1]))
    fig, axes = plt.subplots(3, 2, figsize=(11, 8.5), sharex=True)
    for ax, (key, label, bounds, ref) in zip(axes.T.ravel(), panels, strict=True):
        for r in results:
            if not r.sampled:
                continue
            color = "tab:blue" if r.holds else "tab:red"
            ax.plot(r.sampled["t"], r.sampled[key], color=color, lw=0.5,
                    alpha=0.35 if r.holds else 0.9)
        if ref is not None:
            ax.axhline(ref, color="k", lw=0.8)
        if bounds is not None:
            for b in bounds:
                if b is not None:
                    ax.axhline(b, color="r", lw=0.8, ls="--")
        if key.startswith("MR"):
            ax.set_ylim(0.9 * bounds[0], 1.1 * bounds[1])
        ax.axvline(hold_from_s, color="0.5", lw=0.8, ls=":")
        ax.set_ylabel(label)
        ax.grid(True, lw=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"{title}\nblue: holds from {hold_from_s:g} s, red: does not; "
                 "dashed: bounds", fontsize=10)
    return _save(fig, path)


# --- text ------------------------------------------------------------------------


def _fmt(v: Any, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def format_summary(summary: Mapping[str, Any]) -> str:
    k = summary["kpis"]
    lines = [
        f"campaign: {summary['controller']}, {summary['n_runs']} runs, seeds "
        f"{summary['seed0']}..{summary['seed0'] + summary['n_runs'] - 1}, executor "
        f"{summary['executor']} ({summary['workers']} workers), "
        f"{summary['wall_s']:.1f} s wall, {summary['runs_per_minute']:.1f} runs/min",
        f"constraint_hold_rate (every constraint from {summary['hold_from_s']:g} s): "
        f"{summary['constraint_hold_rate']:.3f} ({summary['n_holding']}/{summary['n_runs']})"
        f", failed runs: {summary['n_failed_runs']}",
        "",
        "| KPI | n | mean | std | p5 | p50 | p95 | max |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, d in k.items():
        if d["n"] == 0:
            lines.append(f"| {key} | 0 ({d['n_undefined']} undefined) | | | | | | |")
            continue
        und = f" (+{d['n_undefined']} undef.)" if d["n_undefined"] else ""
        lines.append(f"| {key} | {d['n']}{und} | {d['mean']:.4g} | {d['std']:.3g} | "
                     f"{d['p5']:.4g} | {d['p50']:.4g} | {d['p95']:.4g} | {d['max']:.4g} |")
    if summary["violated_limits"]:
        lines.append("")
        lines.append("limits violated somewhere in the window (runs, worst excess):")
        for name, e in summary["violated_limits"].items():
            lines.append(f"  {name}: {e['runs']} runs, worst {e['worst']:.4g}")
    lines.append("")
    lines.append("worst runs (re-run one in the full ROS graph with its command):")
    for row in summary["worst_runs"]:
        if "error" in row:
            lines.append(f"  seed {row['seed']}: FAILED {row['error']}")
        else:
            errs = ", ".join(f"{n} {_fmt(v, '.3f')}" for n, v in row["static_error_pct"].items())
            lines.append(f"  seed {row['seed']}: holds={row['holds']}, verified from "
                         f"{_fmt(row['constraints_verified_s'])} s, static errors % {errs}")
        lines.append(f"    {row['sil_command']}")
    return "\n".join(lines)



# --- main ------------------------------------------------------------------------


def _progress(total: int, enabled: bool, label: str):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=label, unit="run", file=sys.stderr, dynamic_ncols=True)


@contextlib.contextmanager
def local_cluster(n_workers: int | None):
    """A Dask LocalCluster on loopback for --local-cluster (its address), else None."""
    if n_workers is None:
        yield None
        return
    import distributed

    with distributed.LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    with local_cluster(args.local_cluster) as address:
        if address is not None:
            args.scheduler = address
        return _run(args, argv)


def _run(args: argparse.Namespace, argv: Sequence[str] | None) -> int:
    specs = campaign_specs(args.n, args.controller, args.seed0, tuple(args.setpoint),
                           t_end_s=args.t_end, start=args.start)
    kind = "serial" if args.serial else ("dask" if args.scheduler else "process")
    try:
        executor = make_executor(kind, workers=args.workers, address=args.scheduler,
                                 timeout_s=args.scheduler_timeout)
    except ControllerError as err:
        print(f"campaign.py: {err}", file=sys.stderr)
        return 2
    source = source_revision()  # before the runs: what they are made with
    bar = _progress(len(specs), not args.no_progress, f"{args.controller} campaign")
    n_bad = [0]

    def on_result(r: RunResult) -> None:
        n_bad[0] += 0 if r.holds else 1
        if bar is not None:
            bar.update(1)
            bar.set_postfix(not_holding=n_bad[0], refresh=False)

    t0 = time.perf_counter()
    try:
        with executor:
            results = run_campaign(specs, executor, on_result=on_result)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    meta = {
        "controller": args.controller,
        "setpoint": list(args.setpoint),
        "seed0": args.seed0,
        "t_start_s": specs[0].t_start_s,
        "t_end_s": args.t_end,
        "start": args.start,
        "executor": executor.name,
        "scheduler": args.scheduler,
        "local_cluster": args.local_cluster,
        "source": source,
        "workers": executor.workers,
        "wall_s": wall,
        "runs_per_minute": 60.0 * len(specs) / wall,
        "host": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "command": "scripts/campaign.py " + " ".join(sys.argv[1:] if argv is None else argv),
    }
    summary = summarise(results, worst=args.worst, meta=meta)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2) + "\n")
    (out / "runs.json").write_text(json.dumps(jsonable([r.to_dict() for r in results]),
                                              indent=1) + "\n")
    files = [out / "summary.json", out / "runs.json"]
    if not args.no_plots:
        title = (f"{args.controller.upper()} campaign: {len(specs)} dispersed runs, seeds "
                 f"{args.seed0}..{args.seed0 + len(specs) - 1}, hold rate "
                 f"{summary['constraint_hold_rate']:.2f}")
        files.append(plot_histograms(results, title, out / "histograms.png", HOLD_FROM_S))
        files.append(plot_envelope(results, args.setpoint, title, out / "envelope.png",
                                   HOLD_FROM_S))
    print(format_summary(summary))
    if args.t_end != 3.0:
        print(f"note: runs end at {args.t_end:g} s; scripts/sil.py always runs to 3 s")
    for r in results:
        if not r.ok:
            print(f"seed {r.spec.seed} raised: {r.error}", file=sys.stderr)
    print(f"wrote {', '.join(str(f) for f in files)}")
    return 1 if summary["n_failed_runs"] else 0


if __name__ == "__main__":
    sys.exit(main())
