"""The scenario table (issue #15): every library scenario with OL, PID, LQR and MPC.

`run_scenario_table(request, executor)` runs each scenario of the library
(`bench.scenario`) once per controller, in process (`campaign.run_one` with
`RunSpec.scenario`: `scenario_run.run_scenario`, the true state scored on the
one scoring path), and for the scenarios with noisy sensors once more with the
MPC fed by the Kalman filter (`registry.build_controller(..., estimator="kalman")`).
`format_table` writes docs/scenarios.md: per scenario and controller when every
limit holds from (`constraints_verified_s`), the worst violation (the limit with
the largest excess relative to its bound), when it peaks and when it ends, the
static errors, the highest speeds, the MPC's steps with slack and the steps at a
valve rate limit; then the scenarios where the MPC holds every limit and a
baseline does not, by two criteria: throughout the analysed window, and from
1.9 s (the seed paper's "feasible and acceptable" time, docs/results.md note 2).

A scenario is a *binding case* when some controller violates a limit in the
window, or when all three closed-loop controllers bring the same limit within
`scenario_run.BINDING_TOL` of its bound (a valve at its rate or section limit);
`plot_binding_case` draws p_CC and that limit's quantity with its bound for the
four controllers. `hold_rate_table` formats the per-scenario campaigns'
summaries (`campaign_report`, one folder per scenario and controller).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lpre_controller.bench.campaign import RunResult, RunSpec, holds_from, run_campaign
from lpre_controller.bench.executors import RunExecutor
from lpre_controller.bench.operating_points import HOLD_FROM_S
from lpre_controller.bench.scenario import list_scenarios, load_scenario
from lpre_controller.bench.scenario_run import (
    BINDING_TOL,
    SLACK_TOL,
    scenario_setpoint,
    window_start_s,
)
from lpre_plant.evaluation.figures import new_figure, save_figure
from lpre_plant.evaluation.scoring import align_commands, scoring_limits
from lpre_plant.model.limits import evaluate_limits

__all__ = ["CONTROLLERS", "LABEL", "ESTIMATOR_SCENARIOS", "TableRequest", "Case",
           "table_specs", "run_scenario_table", "binding_limit", "mpc_holds_where_baselines_do_not",
           "format_table", "plot_binding_case", "hold_rate_table", "splice",
           "write_scenario_doc"]

CONTROLLERS = ("ol", "pid", "lqr", "mpc")
#: Row label by (controller, estimator).
LABEL = {("ol", "none"): "OL", ("pid", "none"): "PID", ("lqr", "none"): "LQR",
         ("mpc", "none"): "MPC", ("mpc", "kalman"): "MPC + Kalman"}
#: The library scenarios with noisy sensors, run again with the MPC on the Kalman filter.
ESTIMATOR_SCENARIOS = ("sensors_noisy", "dispersed_fault_noisy")
_BASELINES = ("pid", "lqr")
_COLOR = {"OL": "0.45", "PID": "tab:orange", "LQR": "tab:green", "MPC": "tab:blue",
          "MPC + Kalman": "tab:purple"}


@dataclass(frozen=True)
class TableRequest:
    """What the table runs: scenarios (None: the whole library), controllers, the
    scenarios that get an MPC + Kalman row too."""

    scenarios: tuple[str, ...] | None = None
    controllers: tuple[str, ...] = CONTROLLERS
    estimator_scenarios: tuple[str, ...] = ESTIMATOR_SCENARIOS

    def names(self) -> tuple[str, ...]:
        return (tuple(n for n, _ in list_scenarios()) if self.scenarios is None
                else self.scenarios)


@dataclass(frozen=True)
class Case:
    """One scenario's results by row label, and its description."""

    name: str
    description: str
    results: Mapping[str, RunResult]


def table_specs(request: TableRequest) -> list[RunSpec]:
    """One RunSpec per scenario and row, each on the scenario's own seed, with traces."""
    specs = []
    for name in request.names():
        sc = load_scenario(name)
        rows = [(c, "none") for c in request.controllers]
        if name in request.estimator_scenarios and "mpc" in request.controllers:
            rows.append(("mpc", "kalman"))
        specs += [RunSpec(controller=c, scenario=name, seed=sc.seed, estimator=e,
                          keep_trace=True) for c, e in rows]
    return specs


def run_scenario_table(request: TableRequest, executor: RunExecutor,
                       on_result: Callable[[RunResult], None] | None = None) -> list[Case]:
    """Run every row of the table on executor; the cases in the library's order."""
    specs = table_specs(request)
    results = run_campaign(specs, executor, on_result=on_result)
    cases: dict[str, dict[str, RunResult]] = {}
    for r in results:
        assert r.spec.scenario is not None  # table_specs names one on every spec
        cases.setdefault(r.spec.scenario, {})[LABEL[(r.spec.controller, r.spec.estimator)]] = r
    return [Case(name, load_scenario(name).description, rows) for name, rows in cases.items()]


# --- reading the results -------------------------------------------------------------


def _violations(r: RunResult) -> Mapping[str, Mapping[str, float]]:
    return {} if r.kpis is None else r.kpis["extras"]["violations"]


def _always_held(r: RunResult) -> bool:
    return r.kpis is not None and bool(r.kpis["constraints_always_held"])


def binding_limit(case: Case) -> str | None:
    """The limit that binds in case (module docstring), None when none does: the one
    violated with the largest relative excess, else the one all closed-loop
    controllers touch with the smallest margin."""
    worst: dict[str, float] = {}
    for r in case.results.values():
        for name, v in _violations(r).items():
            worst[name] = max(worst.get(name, 0.0), v["worst_rel"])
    if worst:
        return max(worst, key=lambda n: worst[n])
    margins = [r.kpis["extras"]["min_margin_rel"] for lab, r in case.results.items()
               if r.kpis is not None and lab in ("PID", "LQR", "MPC")]
    if len(margins) < 3:
        return None
    touched = [n for n in margins[0] if all(m[n] <= BINDING_TOL for m in margins)]
    return min(touched, key=lambda n: max(m[n] for m in margins)) if touched else None


def mpc_holds_where_baselines_do_not(cases: Sequence[Case], *, from_s: float | None = None
                                     ) -> list[tuple[str, list[str]]]:
    """(scenario, baselines that do not hold) where the MPC holds every limit: throughout
    the window (from_s None) or from from_s (`campaign.holds_from`)."""
    def holds(r: RunResult) -> bool:
        if r.kpis is None:
            return False
        return _always_held(r) if from_s is None else holds_from(r.kpis, from_s)

    out = []
    for case in cases:
        mpc = case.results.get("MPC")
        if mpc is None or not holds(mpc):
            continue
        labels = [LABEL[(b, "none")] for b in _BASELINES]
        bad = [lab for lab in labels if lab in case.results and not holds(case.results[lab])]
        if bad:
            out.append((case.name, bad))
    return out


# --- text ------------------------------------------------------------------------------


def _f(v: Any, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def _held_from(r: RunResult) -> str:
    k = r.kpis
    assert k is not None
    if k["constraints_always_held"]:
        return f"{k['constraints_verified_s']:.3f} (throughout)"
    return "never (violated at the end)" if k["constraints_verified_s"] is None \
        else f"{k['constraints_verified_s']:.3f}"


def _worst(r: RunResult) -> str:
    v = _violations(r)
    if not v:
        return "-"
    name = max(v, key=lambda n: v[n]["worst_rel"])
    w = v[name]
    more = f" (+{len(v) - 1} more)" if len(v) > 1 else ""
    return (f"{name} +{w['worst']:.4g} at {w['t_worst_s']:.3f} s "
            f"(to {w['last_s']:.3f} s){more}")


def _row(label: str, r: RunResult) -> str:
    if r.kpis is None:
        return f"| {label} | failed: {(r.error or '').splitlines()[0]} |" + " |" * 7
    k, e = r.kpis, r.kpis["extras"]
    se = k["static_error_pct"]
    errs = " / ".join(_f(se[n]) for n in ("p_CC", "MR_CC", "MR_GG", "MR_PI"))
    slack = f"{e['slack_steps']} (max {e['max_slack']:.3g})" if label.startswith("MPC") else "-"
    return (f"| {label} | {_held_from(r)} | {'yes' if holds_from(k) else 'no'} | {_worst(r)} | "
            f"{errs} | {k['max_omega_H']:.4f} / {k['max_omega_O']:.4f} | {slack} | "
            f"{e['rate_limited_steps']} / {e['closed_loop_steps']} |")


_HEADER = ("| controller | every limit held from [s] | holds from 1.9 s | worst violation "
           "(excess, peak, end) | static error p_CC / MR_CC / MR_GG / MR_PI [%] | "
           "max omega_H / omega_O | MPC steps with slack > " f"{SLACK_TOL:g}" " | steps at a "
           "valve rate limit / steps |\n|---|---|---|---|---|---|---|---|")


def format_table(cases: Sequence[Case], command: str, figures: Mapping[str, Path],
                 doc_dir: Path, source: Mapping[str, Any] | None = None) -> str:
    """The scenario section of docs/scenarios.md (markdown); figures by scenario name,
    linked relative to doc_dir."""
    rev = "" if not source else f" (source {source.get('commit', '?')[:7]}" + \
        (", uncommitted changes" if source.get("uncommitted") else "") + ")"
    quoted = f"`` {command} ``" if "`" in command else f"`{command}`"  # markdown code span
    lines = [f"Command: {quoted}{rev}.", "",
             "Each row is one in-process run of the scenario with its own seed "
             "(`lpre_controller.bench.scenario_run.run_scenario`), scored on the true state "
             f"from the later of 1.5 s and the hand-over; a run *holds from 1.9 s* when every "
             f"limit holds from {HOLD_FROM_S:g} s to the end (docs/results.md, note 2). "
             "Worst violation: the limit with the largest excess relative to its bound, the "
             "excess in the limit's unit, when it peaks and when it last exceeds. Static "
             "errors: the last 0.1 s against the setpoint in force at the end (a throttle "
             "profile's last plateau).", ""]
    for case in cases:
        lines += [f"### {case.name}", "", case.description, "", _HEADER]
        lines += [_row(label, r) for label, r in case.results.items()]
        bound = binding_limit(case)
        if bound is not None:
            lines += ["", f"Binding: **{bound}**."]
        if case.name in figures:
            fig = figures[case.name].resolve()
            rel = fig.relative_to(doc_dir) if fig.is_relative_to(doc_dir) else fig
            lines += ["", f"![{case.name}: p_CC and {bound}]({rel.as_posix()})"]
        lines.append("")
    for what, from_s in (("throughout the analysed window", None),
                         (f"from {HOLD_FROM_S:g} s", HOLD_FROM_S)):
        found = mpc_holds_where_baselines_do_not(cases, from_s=from_s)
        lines.append(f"**The MPC holds every limit {what} where a baseline does not**: " + (
            "; ".join(f"{n} ({', '.join(b)} not)" for n, b in found) if found else "none")
            + ".")
        lines.append("")
    return "\n".join(lines)


# --- figures ---------------------------------------------------------------------------


def _quantity(trace: Mapping[str, np.ndarray], name: str, scaling: Any
              ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """t, the limit's quantity and its lower and upper bound along a run's trace."""
    al = align_commands(trace["t"], trace["x"], trace["t_ctrl"], trace["u_cmd"])
    rep = evaluate_limits(al.x, al.u, scaling, scoring_limits(), u_rate=al.u_rate)
    j = rep.names.index(name)
    return al.t_s, rep.value[:, j], float(rep.lower[0, j]), float(rep.upper[0, j])


def plot_binding_case(case: Case, bound: str, path: Path, scaling: Any) -> Path:
    """p_CC (with the reference) and the binding limit's quantity with its bound, every row."""
    sc = load_scenario(case.name)
    t0 = window_start_s(sc)
    fig, axes = new_figure(2, 1, figsize=(9, 6.5), sharex=True)
    lo = hi = math.nan
    for label, r in case.results.items():
        if r.trace is None:
            continue
        tr = r.trace
        after = tr["t"] >= sc.window_start_s
        color = _COLOR.get(label, "k")
        axes[0].plot(tr["t"][after], tr["x"][after, 2], color=color, lw=1.1, label=label)
        t, v, lo, hi = _quantity(tr, bound, scaling)
        keep = t >= sc.window_start_s
        axes[1].plot(t[keep], v[keep], color=color, lw=1.0, label=label)
        if "p_cc_r" in tr and label == "MPC":
            axes[0].step(tr["t_ctrl"][-len(tr["p_cc_r"]):], tr["p_cc_r"], where="post",
                         color="k", lw=0.8, ls=":", label="rate-limited p_CC_r")
    if sc.throttle is None:
        axes[0].axhline(scenario_setpoint(sc)[0], color="k", lw=0.8, ls=":", label="p_CC_r")
    for i, b in enumerate(b for b in (lo, hi) if math.isfinite(b)):
        axes[1].axhline(b, color="r", lw=1.0, ls="--", label="bound" if i == 0 else None)
    for ax in axes:
        ax.axvline(t0, color="0.6", lw=0.8, ls=":")
        ax.axvline(HOLD_FROM_S, color="0.6", lw=0.8, ls="-.")
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7, loc="best", ncol=3)
    axes[0].set_ylabel("p_CC [-]")
    axes[1].set_ylabel(bound)
    axes[1].set_xlabel(f"t [s]  (dotted: scoring from {t0:g} s; dash-dot: {HOLD_FROM_S:g} s)")
    fig.suptitle(f"{case.name}: {case.description}", fontsize=9)
    return save_figure(fig, path)


# --- the campaigns' hold rates -----------------------------------------------------------


def hold_rate_table(campaign_dir: Path) -> str:
    """A row per campaign summary under campaign_dir (DIR/*/summary.json, as
    scripts/campaign.py writes them), sorted by scenario and controller."""
    rows = []
    for path in sorted(campaign_dir.glob("*/summary.json")):
        s = json.loads(path.read_text())
        if not s.get("scenario"):
            continue
        rows.append(s)
    order = {c: i for i, c in enumerate(CONTROLLERS)}
    rows.sort(key=lambda s: (s["scenario"], order.get(s["controller"], 9), s["estimator"]))
    lines = ["| scenario | controller | runs (seeds) | holds from 1.9 s | holds throughout | "
             "seeds not holding from 1.9 s | failed | executor | wall [s] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for s in rows:
        label = LABEL.get((s["controller"], s.get("estimator", "none")), s["controller"])
        bad = s["seeds_not_holding"]
        shown = ", ".join(str(b) for b in bad[:8]) + (f", ... ({len(bad)})" if len(bad) > 8
                                                      else "")
        lines.append(f"| {s['scenario']} | {label} | {s['n_runs']} ({s['seed0']}.."
                     f"{s['seed0'] + s['n_runs'] - 1}) | {s['constraint_hold_rate']:.2f} | "
                     f"{s['constraints_always_held_rate']:.2f} | {shown or '-'} | "
                     f"{s['n_failed_runs']} | {s['executor']} | {s['wall_s']:.0f} |")
    return "\n".join(lines) + "\n"


# --- the document ----------------------------------------------------------------------

_BEGIN, _END = "<!-- generated: {name} begin -->", "<!-- generated: {name} end -->"


def splice(document: str, name: str, text: str) -> str:
    """document with the generated section `name` replaced by text (appended, between
    its markers, when the document has none): the hand-written text around it stays."""
    begin, end = _BEGIN.format(name=name), _END.format(name=name)
    block = f"{begin}\n{text.rstrip()}\n{end}"
    if begin in document and end in document:
        head, rest = document.split(begin, 1)
        return head + block + rest.split(end, 1)[1]
    return (document.rstrip() + "\n\n" if document.strip() else "") + block + "\n"


def write_scenario_doc(cases: Sequence[Case], out: Path, figures_dir: Path, command: str,
                       scaling: Any, campaigns: Path | None = None,
                       campaigns_command: str = "", source: Mapping[str, Any] | None = None
                       ) -> list[Path]:
    """Draw a figure per binding case into figures_dir and splice the table (and, with
    campaigns, the hold-rate table) into out; the files written."""
    figures_dir.mkdir(parents=True, exist_ok=True)
    figures: dict[str, Path] = {}
    for case in cases:
        bound = binding_limit(case)
        if bound is not None:
            figures[case.name] = plot_binding_case(case, bound, figures_dir / f"{case.name}.png",
                                                   scaling)
    doc = out.read_text() if out.exists() else "# Scenarios\n"
    doc = splice(doc, "table", format_table(cases, command, figures, out.parent.resolve(),
                                            source))
    if campaigns is not None:
        text = (f"Commands: {campaigns_command}\n\n" if campaigns_command else "") + \
            hold_rate_table(campaigns)
        doc = splice(doc, "hold rates", text)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(doc)
    return [out, *figures.values()]
