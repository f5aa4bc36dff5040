"""A robustness campaign run and reported: what scripts/campaign.py does.

`run_campaign_report(request, out)` runs request.n dispersed closed-loop runs
of one controller (run i on seed seed0 + i, `campaign.run_one`), at a setpoint
or in a scenario of the library (request.scenario: its seed replaced by
seed0 + i), on the
executor the request names (a local process pool, a Dask scheduler, a Dask
cluster started on loopback for the campaign, or this process), summarises
them (`campaign.summarise`, with the request and the machine as metadata) and
writes DIR/summary.json, DIR/runs.json and, unless plots is False,
DIR/histograms.png (the KPI distributions) and DIR/envelope.png (every run's
p_CC, speeds and mixture ratios over their bounds). `format_summary` is the
text printed: the hold rate, a KPI table and the worst runs, each with the
scripts/sil.py command that re-runs it in the full ROS graph.
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lpre_controller.bench.campaign import RunResult, campaign_specs, run_campaign, summarise
from lpre_controller.bench.executors import local_cluster, make_executor
from lpre_controller.bench.operating_points import (
    HOLD_FROM_S,
    NOMINAL_SETPOINT,
    RUN_END_S,
    Setpoint4,
)
from lpre_controller.bench.provenance import jsonable, source_revision
from lpre_plant.cli.output_folder import make_output_folder
from lpre_plant.evaluation.figures import new_figure, save_figure
from lpre_plant.model.limits import nominal_limits

__all__ = [
    "RunProgress",
    "CampaignOutcome",
    "CampaignRequest",
    "format_summary",
    "plot_envelope",
    "plot_histograms",
    "run_campaign_report",
]


@dataclass(frozen=True)
class CampaignRequest:
    """One campaign: n runs of controller on seeds seed0 .., at setpoint, to t_end_s,
    with start (RunSpec.start); where they run (serial: this process; scheduler: a
    Dask scheduler address, waited for scheduler_timeout_s; local_cluster: a Dask
    cluster of that many workers on loopback; else a pool of `workers` processes);
    worst: the worst runs listed; plots: write the figures; command: the command
    line, recorded in summary.json; scenario: a library scenario's name (or a
    file's path) instead of setpoint, t_end_s and start; estimator: none | kalman."""

    controller: str
    n: int
    seed0: int = 0
    setpoint: Setpoint4 = NOMINAL_SETPOINT
    t_end_s: float = RUN_END_S
    start: str = "reference"
    serial: bool = False
    workers: int | None = None
    scheduler: str | None = None
    scheduler_timeout_s: float = 30.0
    local_cluster: int | None = None
    worst: int = 5
    plots: bool = True
    command: str = ""
    scenario: str | None = None
    estimator: str = "none"


@dataclass(frozen=True)
class CampaignOutcome:
    """The summary (summary.json), every run's result, the files written."""

    summary: Mapping[str, Any]
    results: tuple[RunResult, ...]
    files: tuple[Path, ...]


class RunProgress:
    """A tqdm bar of the runs on stderr (counting those not holding), or nothing;
    start(total) and update(result) fit run_campaign_report's on_start / on_result."""

    def __init__(self, enabled: bool, label: str) -> None:
        self.enabled, self.label, self.n_bad = enabled, label, 0
        self.bar: Any = None

    def start(self, total: int) -> None:
        if self.enabled:
            import sys

            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=self.label, unit="run", file=sys.stderr,
                            dynamic_ncols=True)

    def update(self, r: RunResult) -> None:
        self.n_bad += 0 if r.holds else 1
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(not_holding=self.n_bad, refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# --- figures ---------------------------------------------------------------------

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
    """Histograms of the KPIs over the runs, the hold time and speed bounds marked."""
    fig, axes = new_figure(3, 3, figsize=(11, 8.5))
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
    return save_figure(fig, path)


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
    fig, axes = new_figure(3, 2, figsize=(11, 8.5), sharex=True)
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
        if key.startswith("MR") and bounds is not None:
            lo, hi = bounds
            assert lo is not None  # a mixture-ratio band has both ends
            ax.set_ylim(0.9 * lo, 1.1 * hi)
        ax.axvline(hold_from_s, color="0.5", lw=0.8, ls=":")
        ax.set_ylabel(label)
        ax.grid(True, lw=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"{title}\nblue: holds from {hold_from_s:g} s, red: does not; "
                 "dashed: bounds", fontsize=10)
    return save_figure(fig, path)


# --- text ------------------------------------------------------------------------


def _fmt(v: Any, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def format_summary(summary: Mapping[str, Any]) -> str:
    """The campaign in text: hold rate, a KPI distribution table, the worst runs."""
    k = summary["kpis"]
    where = f" in scenario {summary['scenario']}" if summary.get("scenario") else ""
    lines = [
        f"campaign: {summary['controller']}{where}, {summary['n_runs']} runs, seeds "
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


# --- the campaign ----------------------------------------------------------------


def run_campaign_report(request: CampaignRequest, out: Path,
                        on_start: Callable[[int], None] | None = None,
                        on_result: Callable[[RunResult], None] | None = None
                        ) -> CampaignOutcome:
    """Run the campaign of request and write its files into out (module docstring).

    on_start(n_runs) is called once the executor is up, on_result(result) as each
    run ends. Raises ControllerError when the executor cannot be made (an
    unreachable scheduler, a bad worker count), OutputFolderError when out cannot be
    created or written (checked first, before any run).
    """
    make_output_folder(out)
    with local_cluster(request.local_cluster) as address:
        scheduler = request.scheduler if address is None else address
        return _run(request, scheduler, out, on_start, on_result)


def _run(request: CampaignRequest, scheduler: str | None, out: Path,
         on_start: Callable[[int], None] | None,
         on_result: Callable[[RunResult], None] | None) -> CampaignOutcome:
    setpoint, t_end_s, start = tuple(request.setpoint), request.t_end_s, request.start
    if request.scenario is not None:
        from lpre_controller.bench.scenario import load_scenario
        from lpre_controller.bench.scenario_run import scenario_setpoint

        sc = load_scenario(request.scenario)  # a bad name fails here, before any run
        setpoint, t_end_s, start = scenario_setpoint(sc), sc.t_end_s, sc.start
        t_start_s: float = sc.window_start_s
    specs = campaign_specs(request.n, request.controller, request.seed0, setpoint,
                           t_end_s=t_end_s, start=start, scenario=request.scenario,
                           estimator=request.estimator)
    if request.scenario is None:
        t_start_s = specs[0].t_start_s
    kind = "serial" if request.serial else ("dask" if scheduler else "process")
    executor = make_executor(kind, workers=request.workers, address=scheduler,
                             timeout_s=request.scheduler_timeout_s)
    source = source_revision()  # before the runs: what they are made with
    if on_start is not None:
        on_start(len(specs))
    t0 = time.perf_counter()
    with executor:
        results = run_campaign(specs, executor, on_result=on_result)
    wall = time.perf_counter() - t0
    meta = {
        "controller": request.controller,
        "scenario": request.scenario,
        "estimator": request.estimator,
        "setpoint": list(setpoint),
        "seed0": request.seed0,
        "t_start_s": t_start_s,
        "t_end_s": t_end_s,
        "start": start,
        "executor": executor.name,
        "scheduler": scheduler,
        "local_cluster": request.local_cluster,
        "source": source,
        "workers": executor.workers,
        "wall_s": wall,
        "runs_per_minute": 60.0 * len(specs) / wall,
        "host": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "command": request.command,
    }
    summary = summarise(results, worst=request.worst, meta=meta)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2) + "\n")
    (out / "runs.json").write_text(json.dumps(jsonable([r.to_dict() for r in results]),
                                              indent=1) + "\n")
    files = [out / "summary.json", out / "runs.json"]
    if request.plots:
        what = "" if request.scenario is None else f" in {request.scenario}"
        title = (f"{request.controller.upper()} campaign{what}: {len(specs)} dispersed runs, seeds "
                 f"{request.seed0}..{request.seed0 + len(specs) - 1}, hold rate "
                 f"{summary['constraint_hold_rate']:.2f}")
        files.append(plot_histograms(results, title, out / "histograms.png", HOLD_FROM_S))
        files.append(plot_envelope(results, setpoint, title, out / "envelope.png",
                                   HOLD_FROM_S))
    return CampaignOutcome(summary=summary, results=tuple(results), files=tuple(files))
