"""Throttling after start-up (beyond the seed paper): the study of scripts/throttle.py.

The engine starts up to the nominal point (the continuous phase, as in the
paper), then follows a throttle profile of p_CC_r (`ThrottleStudy.profile`,
by default `schedule.default_profile`). The demand goes through a rate
limiter and the reference of the limited setpoint is interpolated in p_CC_r
between preprocessor references solved on a grid at the nominal mixture
ratios, or taken at the nearest node; the MPC is re-linearised at the
scheduled reference whenever it has moved by `relin_dp`, the open loop holds
the scheduled u_r (`schedule.run_scheduled`).

`analyse` measures a run: per plateau its static errors and settling, over the
run the tracking error and the constraint margins from HOLD_FROM_S on, the
commands held onto the state samples on the one scoring path
(`lpre_plant.evaluation.scoring.align_commands`) and checked against its
limits (`scoring_limits`). `run_throttle_study(study, out, command)` runs every
controller and writes DIR/throttle.md, DIR/throttle.json,
DIR/throttle_tracking.png, DIR/throttle_constraints.png and
DIR/throttle_map.png (the run drawn over the grid of equilibria).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lpre_controller.bench.operating_points import (
    HOLD_FROM_S,
    NOMINAL_SETPOINT,
    RUN_END_S,
    RUN_START_S,
)
from lpre_controller.bench.provenance import jsonable, source_revision
from lpre_controller.bench.schedule import (
    ReferenceGrid,
    ReferenceSchedule,
    ScheduledRun,
    ThrottleProfile,
    default_profile,
    run_scheduled,
)
from lpre_controller.registry import build_controller
from lpre_plant.evaluation.figures import new_figure, save_figure
from lpre_plant.evaluation.scoring import align_commands, command_rates, hold, scoring_limits
from lpre_plant.model.limits import evaluate_limits
from lpre_plant.model.nlss import engine_scaling
from lpre_plant.model.parameters import build_engine
from lpre_plant.model.run_config import RunConfig

__all__ = [
    "LABEL",
    "ThrottleStudy",
    "ThrottleOutcome",
    "analyse",
    "build_grid",
    "format_report",
    "run_throttle_study",
]

LABEL = {"ol": "OL (scheduled u_r)", "mpc": "MPC", "pid": "PID", "lqr": "LQR"}
COLOR = {"ol": "0.4", "mpc": "tab:blue", "pid": "tab:orange", "lqr": "tab:green"}
_MR_PI, _MR_CC, _MR_GG = NOMINAL_SETPOINT[1:]


@dataclass(frozen=True)
class ThrottleStudy:
    """What to run: controllers (of LABEL), the profile, the end of the run [s] (None:
    the last profile point, at least RUN_END_S), the setpoint rate limit [1/s], the
    grid spacing in p_CC_r, the schedule mode (interpolate or switch), the
    re-linearisation step in p_CC_r, whether the MPC keeps its integral state over a
    re-linearisation, and the dispersion seed (-1: the nominal engine)."""

    controllers: tuple[str, ...] = ("mpc", "ol")
    profile: ThrottleProfile = field(default_factory=default_profile)
    t_end_s: float | None = None
    rate_per_s: float = 0.5
    grid_step: float = 0.05
    mode: str = "interpolate"
    relin_dp: float = 0.01
    keep_integral: bool = False
    seed: int = -1

    @property
    def run_end_s(self) -> float:
        """The end of the run [s]."""
        if self.t_end_s is not None:
            return self.t_end_s
        return max(self.profile.points[-1][0], RUN_END_S)


@dataclass(frozen=True)
class ThrottleOutcome:
    """The measures by controller, the text of throttle.md, the files written (none
    when no controller ran) and one line per controller that failed."""

    results: Mapping[str, Mapping[str, Any]]
    text: str
    files: tuple[Path, ...]
    failures: tuple[str, ...]


# --- measures --------------------------------------------------------------------


def analyse(run: ScheduledRun, profile: ThrottleProfile, scaling) -> dict[str, Any]:
    """Plateau static errors and settling, tracking error, constraint margins."""
    aligned = align_commands(run.t, run.x, run.t_ctrl, run.u_cmd)
    t, x = aligned.t_s, aligned.x
    rep = evaluate_limits(x, aligned.u, scaling, scoring_limits(), u_rate=aligned.u_rate)
    late = t >= HOLD_FROM_S
    bad = ~rep.ok & late
    mrs = dict(zip(("MR_CC", "MR_GG", "MR_PI"), scaling.mixture_ratios(x), strict=True))
    p_ref = hold(run.t_ctrl, run.p_cc_r, t)
    demand = hold(run.t_ctrl, run.demand, t)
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
        for name, ref in (("MR_CC", _MR_CC), ("MR_GG", _MR_GG), ("MR_PI", _MR_PI)):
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


def _profile_line(ax, runs) -> None:
    any_run = next(iter(runs.values()))
    ax.plot(any_run.t_ctrl, any_run.demand, color="k", lw=0.8, ls=":", label="demand")
    ax.plot(any_run.t_ctrl, any_run.p_cc_r, color="k", lw=0.9, label="rate-limited p_CC_r")


def plot_tracking(runs: Mapping[str, ScheduledRun], scaling, path: Path) -> Path:
    lim = scoring_limits()
    fig, axes = new_figure(4, 1, figsize=(10, 10), sharex=True)
    _profile_line(axes[0], runs)
    for c, r in runs.items():
        axes[0].plot(r.t, r.x[:, 2], color=COLOR[c], lw=1.1, label=LABEL[c])
        mr_cc, mr_gg, mr_pi = scaling.mixture_ratios(r.x)
        for ax, mr in zip(axes[1:], (mr_cc, mr_gg, mr_pi), strict=True):
            ax.plot(r.t, mr, color=COLOR[c], lw=1.0, label=LABEL[c])
    for ax, name, ref, (lo, hi) in zip(axes[1:], ("MR_CC", "MR_GG", "MR_PI"),
                                       (_MR_CC, _MR_GG, _MR_PI),
                                       (lim.mr_cc, lim.mr_gg, lim.mr_pi), strict=True):
        ax.axhline(ref, color="k", lw=0.8, label="reference")
        ax.axhline(lo, color="r", lw=0.8, ls="--", label="bounds")
        ax.axhline(hi, color="r", lw=0.8, ls="--")
        ax.set_ylim(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo))
        ax.set_ylabel(name)
    axes[0].set_ylabel("p_CC [-]")
    for ax in axes:
        ax.axvline(HOLD_FROM_S, color="0.6", lw=0.8, ls=":")
        ax.axvline(RUN_END_S, color="0.6", lw=0.8, ls="-.")
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7, loc="upper right", ncol=3)
    axes[-1].set_xlabel(f"t [s]  (dotted: {HOLD_FROM_S:g} s, dash-dot: end of start-up, "
                        f"{RUN_END_S:g} s)")
    fig.suptitle("Throttling after start-up: p_CC and mixture ratios", fontsize=10)
    return save_figure(fig, path)


def plot_constraints(runs: Mapping[str, ScheduledRun], path: Path) -> Path:
    lim = scoring_limits()
    fig, axes = new_figure(3, 1, figsize=(10, 8.5), sharex=True)
    for c, r in runs.items():
        axes[0].plot(r.t, r.x[:, 0], color=COLOR[c], lw=1.1, label=f"{LABEL[c]} omega_H")
        axes[0].plot(r.t, r.x[:, 1], color=COLOR[c], lw=1.1, ls="--",
                     label=f"{LABEL[c]} omega_O")
        axes[1].plot(r.t, r.x[:, 3], color=COLOR[c], lw=1.1, label=f"{LABEL[c]} p_GG")
        axes[1].plot(r.t, r.x[:, 2], color=COLOR[c], lw=1.1, ls="--", label=f"{LABEL[c]} p_CC")
        usage = np.max(np.abs(command_rates(r.t_ctrl, r.u_cmd)) / lim.u_rate_max, axis=1)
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
    return save_figure(fig, path)


def plot_map(runs: Mapping[str, ScheduledRun], grid: ReferenceGrid, path: Path) -> Path:
    """The run in the (p_CC, omega) plane over the grid of equilibria and the bound."""
    lim = scoring_limits()
    fig, axes = new_figure(1, 2, figsize=(11, 4.8), sharey=True)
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
    return save_figure(fig, path)


# --- text ------------------------------------------------------------------------


def _f(v: float | None, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def format_report(results: Mapping[str, Mapping[str, Any]], study: ThrottleStudy) -> str:
    """throttle.md: the settings, a row per controller, a row per controller and plateau."""
    pts = ", ".join(f"{t:g}:{p:g}" for t, p in study.profile.points)
    lines = ["# Throttling (scripts/throttle.py)\n",
             f"profile {pts}; rate limit {study.rate_per_s:g} /s; grid step "
             f"{study.grid_step:g}; mode {study.mode}; re-linearise every "
             f"{study.relin_dp:g}; keep integral {study.keep_integral}; seed {study.seed}; "
             f"run {RUN_START_S:g} to {study.run_end_s:g} s; tracking errors from "
             f"{max(study.profile.points[0][0], HOLD_FROM_S):g} s\n",
             f"| controller | constraints held from {HOLD_FROM_S:g} s | min margin (limit) | "
             "max omega_H | "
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
            lines.append(f"\n{LABEL[c]}: {n} violated after {HOLD_FROM_S:g} s for "
                         f"{v['time_s']:.3f} s, "
                         f"worst excess {v['worst']:.4g}")
    return "\n".join(lines) + "\n"


# --- the study -------------------------------------------------------------------


def build_grid(step: float, profile: ThrottleProfile) -> ReferenceGrid:
    """Preprocessor references every `step` in p_CC_r over the profile's range (and 1.0)."""
    from lpre_preproc.equilibrium import build_preprocessor

    lo, hi = profile.p_range
    lo, hi = min(lo, 1.0), max(hi, 1.0)
    n = max(1, int(math.ceil((hi - lo) / step - 1e-9)))
    values = np.unique(np.round(np.concatenate([np.linspace(lo, hi, n + 1),
                                                [p for _, p in profile.points]]), 10))
    pre = build_preprocessor()
    return ReferenceGrid.from_solver(pre.solve, values, _MR_PI, _MR_CC, _MR_GG)


def run_throttle_study(study: ThrottleStudy, out: Path, command: str) -> ThrottleOutcome:
    """Run every controller of study and, if any ran, write its files into out.

    command is recorded in throttle.json. Raises ControllerError (a ScheduleError)
    for a grid the preprocessor cannot solve.
    """
    grid = build_grid(study.grid_step, study.profile)
    source = source_revision()  # before the runs: what they are made with
    scaling = engine_scaling(build_engine())
    config = RunConfig(seed=study.seed, t_end_s=study.run_end_s)
    runs: dict[str, ScheduledRun] = {}
    results: dict[str, dict[str, Any]] = {}
    failures: list[str] = []
    for c in study.controllers:
        schedule = ReferenceSchedule(grid, study.profile, rate_max_per_s=study.rate_per_s,
                                     mode=study.mode, relinearise_dp=study.relin_dp)
        t0 = time.perf_counter()
        try:
            ctrl = build_controller(c)
            runs[c] = run_scheduled(ctrl, schedule, config, keep_integral=study.keep_integral)
        except Exception as err:  # noqa: BLE001 - report a missing controller, go on
            failures.append(f"{LABEL[c]} failed: {type(err).__name__}: {err}")
            continue
        results[c] = analyse(runs[c], study.profile, scaling)
        results[c]["wall_s"] = time.perf_counter() - t0
    if not runs:
        return ThrottleOutcome(results={}, text="", files=(), failures=tuple(failures))
    out.mkdir(parents=True, exist_ok=True)
    text = format_report(results, study)
    (out / "throttle.md").write_text(text)
    doc = {"profile": [list(p) for p in study.profile.points], "rate_per_s": study.rate_per_s,
           "grid_p_CC_r": grid.p_cc.tolist(), "mode": study.mode, "relin_dp": study.relin_dp,
           "keep_integral": study.keep_integral, "seed": study.seed,
           "t_end_s": study.run_end_s, "command": command, "source": source,
           "results": results}
    (out / "throttle.json").write_text(json.dumps(jsonable(doc), indent=1) + "\n")
    figs = (plot_tracking(runs, scaling, out / "throttle_tracking.png"),
            plot_constraints(runs, out / "throttle_constraints.png"),
            plot_map(runs, grid, out / "throttle_map.png"))
    return ThrottleOutcome(results=results, text=text,
                           files=(out / "throttle.md", out / "throttle.json", *figs),
                           failures=tuple(failures))
