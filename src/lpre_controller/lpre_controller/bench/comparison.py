"""The seed paper's comparison (Table 1, Figs. 3-5) on this bench, and its files.

Open loop against MPC at the three operating points
(`operating_points.OPERATING_POINTS`), plus PID and LQR columns, each an
in-process closed loop of the continuous phase (`campaign.run_one`, scored
on the one scoring path of `lpre_plant.evaluation.scoring`, as
scripts/report.py scores a recording). The open loop holds the
preprocessor's u_r: the engine's nominal command u = 1 at the nominal point,
the preprocessor's command elsewhere (seed paper Sec. 4.1). A controller that
cannot be built is reported as missing in the table.

`run_comparison(request, out)` is what scripts/compare.py does: it runs the
cases and writes DIR/table.md (ours, and ours next to the paper's Table 1,
and the issue's targets as measured), DIR/table.csv (one row per point,
controller and indicator, with the paper's value where it has one),
DIR/kpis.json and the figures of `comparison_figures`. `record_cases` re-runs
cases in the full ROS graph through scripts/sil.py (a subprocess), each
recorded to MCAP and scored from the recording, and says how far the
recorded KPIs are from the in-process ones.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lpre_controller.bench.campaign import RunResult, RunSpec, run_campaign
from lpre_controller.bench.comparison_figures import (
    LABEL,
    plot_mixture_ratios,
    plot_p_cc,
    plot_speeds,
)
from lpre_controller.bench.executors import make_executor
from lpre_controller.bench.operating_points import HOLD_FROM_S, OPERATING_POINTS
from lpre_controller.bench.provenance import jsonable, source_revision
from lpre_plant.cli.output_folder import make_output_folder

__all__ = [
    "CONTROLLERS",
    "PAPER_TABLE1",
    "ROWS",
    "Comparison",
    "ComparisonRequest",
    "markdown_table",
    "record_cases",
    "run_comparison",
]

#: The comparison's controllers, in the order of its table's columns.
CONTROLLERS = ("ol", "mpc", "pid", "lqr")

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

Results = Mapping[tuple[str, str], RunResult]


@dataclass(frozen=True)
class ComparisonRequest:
    """Which cases to run and where: controllers (of CONTROLLERS), the dispersion seed
    (-1: the nominal engine), the start sequence (RunSpec.start), and the executor
    (serial, else a local pool of `workers` processes, all cores when None)."""

    controllers: tuple[str, ...] = CONTROLLERS
    seed: int = -1
    start: str = "reference"
    serial: bool = False
    workers: int | None = None


@dataclass(frozen=True)
class Comparison:
    """The results by (point, controller), the text of table.md, the files written,
    one line per missing case and one note per case with failed or fallback steps."""

    results: Results
    text: str
    files: tuple[Path, ...]
    missing: tuple[str, ...]
    notes: tuple[str, ...]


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


def our_table(results: Results, controllers: Sequence[str]) -> str:
    header = ["indicator"] + [f"{p} {LABEL[c]}" for p in OPERATING_POINTS for c in controllers]
    rows = [[label] + [cell(results.get((p, c)), key, spec, und) for p in OPERATING_POINTS
                       for c in controllers]
            for key, label, spec, und in ROWS]
    return markdown_table(header, rows)


def paper_table(results: Results) -> str:
    """Ours next to the paper's, value by value: OL and MPC (the paper's CL)."""
    header = ["indicator"]
    for p in OPERATING_POINTS:
        header += [f"{p} OL paper", f"{p} OL ours", f"{p} MPC paper", f"{p} MPC ours"]
    rows = []
    for key, label, spec, und in ROWS:
        if key not in PAPER_TABLE1:
            continue
        row = [label]
        for p in OPERATING_POINTS:
            ol, cl = PAPER_TABLE1[key][p]
            row += [f"{ol:g}", cell(results.get((p, "ol")), key, spec, und),
                    f"{cl:g}", cell(results.get((p, "mpc")), key, spec, und)]
        rows.append(row)
    return markdown_table(header, rows)


def targets(results: Results) -> list[tuple[str, str, str]]:
    """The issue's targets on our plant, each as (target, measured, met)."""
    out = []
    for p in OPERATING_POINTS:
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


def write_csv(path: Path, results: Results, controllers: Sequence[str]) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["point", "p_CC_r", "controller", "indicator", "value", "paper_value",
                    "status"])
        for p, sp in OPERATING_POINTS.items():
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


# --- the comparison --------------------------------------------------------------


def _table_text(results: Results, request: ComparisonRequest, src: Mapping[str, Any]) -> str:
    ours = our_table(results, request.controllers)
    side = paper_table(results)
    met_md = markdown_table(["target", "measured", "met"], [list(t) for t in targets(results)])
    seed_text = "the nominal engine" if request.seed < 0 else f"dispersion seed {request.seed}"
    made_with = (f"commit {src['commit'][:10]}"
                 + (f" with uncommitted {', '.join(src['uncommitted'])}"
                    if src["uncommitted"] else "")) if src else "an unknown revision"
    return (f"# Comparison (scripts/compare.py, in-process runs, {seed_text})\n\n"
            f"Made with {made_with}.\n\n"
            f"## Ours: every controller\n\n{ours}\n\n"
            f"## Ours next to the seed paper's Table 1\n\n{side}\n\n"
            f"## Targets of issue #7, as measured\n\n{met_md}\n")


def run_comparison(request: ComparisonRequest, out: Path) -> Comparison:
    """Run every (point, controller) case of request and write the files into out.

    Raises ControllerError when the executor cannot be made, OutputFolderError when
    out cannot be created or written (checked first, before any case runs).
    """
    make_output_folder(out)
    specs = [RunSpec(controller=c, setpoint=sp, seed=request.seed, keep_trace=True,
                     start=request.start)
             for sp in OPERATING_POINTS.values() for c in request.controllers]
    keys = [(p, c) for p in OPERATING_POINTS for c in request.controllers]
    executor = make_executor("serial" if request.serial else "process",
                             workers=request.workers)
    src = source_revision()  # before the runs: what they are made with
    with executor:
        ordered = run_campaign(specs, executor)
    results = dict(zip(keys, ordered, strict=True))
    missing = tuple(f"{LABEL[c]} at {p} is missing: {(r.error or '').splitlines()[0]}"
                    for (p, c), r in results.items() if not r.ok)
    out.mkdir(parents=True, exist_ok=True)
    text = _table_text(results, request, src)
    (out / "table.md").write_text(text)
    write_csv(out / "table.csv", results, request.controllers)
    kpis_doc = {f"{p}/{c}": r.to_dict() for (p, c), r in results.items()}
    (out / "kpis.json").write_text(json.dumps(jsonable(kpis_doc), indent=1) + "\n")
    figs = (plot_p_cc(results, out / "p_cc_tracking.png"),
            plot_mixture_ratios(results, out / "mixture_ratios_nominal.png"),
            plot_speeds(results, out / "speeds_maximum.png"))
    solver = {f"{p} {LABEL[c]}": r.solver for (p, c), r in results.items() if r.ok}
    notes = tuple(f"note: {name}: {s['failed']} failed and {s['fallbacks']} fallback steps"
                  for name, s in solver.items() if s.get("failed") or s.get("fallbacks"))
    files = (out / "table.md", out / "table.csv", out / "kpis.json", *figs)
    return Comparison(results=results, text=text, files=files, missing=missing, notes=notes)


# --- ROS graph re-runs -----------------------------------------------------------


def record_cases(cases: Sequence[str], seed: int, out: Path, results: Results, root: Path,
                 start: str = "reference",
                 on_start: Callable[[Sequence[str]], None] | None = None) -> list[str]:
    """Run each CONTROLLER:POINT case through root/scripts/sil.py into out/record/;
    one line per case comparing its recorded KPIs with the in-process ones.

    on_start(command) is called before each run (the command without the interpreter).
    """
    lines = []
    for item in cases:
        c, _, p = item.partition(":")
        run_dir = out / "record" / f"{c}_{p}"
        cmd = [sys.executable, str(root / "scripts" / "sil.py"), "--controller", c,
               "--point", p, "--seed", str(seed), "--start", start, "--out", str(run_dir),
               "--overwrite"]  # a re-run of the comparison replaces its recorded runs
        if on_start is not None:
            on_start(cmd[1:])
        proc = subprocess.run(cmd, cwd=root, check=False)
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
