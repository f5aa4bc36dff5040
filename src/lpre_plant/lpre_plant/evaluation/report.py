"""The report of one run: its KPIs scored, DIR/kpis.json, the plots and the KPI table.

`report_recording(path, ...)` is what scripts/report.py does: read the run
from an MCAP recording (`recorded_run.load_run`), score it on the one scoring
path (`scoring.score_run`: commands held onto the state times, their
velocities checked unless check_rates is False), write DIR/kpis.json (the
KPIs and a "source" entry) and the plots of `plots.PLOT_NAMES`: the four
figures and summary.png, the page of all four with the KPI table and the events
(`events.events_from_recording`: ignitions, hand-over; a scenario's fault times
given as ``events``), which every plot also marks as vertical lines.
`report_from_arrays` does the same on a `RunArrays`, so the tests need no
recording; `format_table` is the KPI table in the order of the seed paper's
Table 1. States are non-dimensional by the nominal engine's equilibrium
(`engine_scaling(build_engine())`).
"""

from __future__ import annotations

import json
import pathlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lpre_plant.evaluation.events import Event, events_from_recording, merge_events
from lpre_plant.evaluation.figures import save_figure
from lpre_plant.evaluation.kpis import Kpis, KpiWindow
from lpre_plant.evaluation.plots import report_figures
from lpre_plant.evaluation.recorded_run import RunArrays, load_run
from lpre_plant.evaluation.scoring import score_run
from lpre_plant.model.limits import OperationalLimits
from lpre_plant.model.scaling import Scaling

__all__ = [
    "Report",
    "format_table",
    "kpi_rows",
    "report_from_arrays",
    "report_recording",
    "write_outputs",
]


@dataclass(frozen=True)
class Report:
    """The KPIs, the aligned arrays they came from and the files written."""

    kpis: Kpis
    t_s: np.ndarray
    x: np.ndarray
    u: np.ndarray
    files: tuple[pathlib.Path, ...]
    events: tuple[Event, ...] = ()


def report_from_arrays(
    run: RunArrays,
    scaling: Scaling,
    *,
    limits: OperationalLimits | None = None,
    window: KpiWindow | None = None,
    check_rates: bool = True,
    out_dir: pathlib.Path | None = None,
    events: Iterable[Event | tuple[float, str]] = (),
) -> Report:
    """KPIs of a run whose state and sections come on different time bases.

    Scored by `scoring.score_run` (limits default to `scoring_limits()`).
    With check_rates (the default: the seed paper counts the valves'
    velocities among its hard constraints, Sec. 1) the sectional velocities
    are checked too. With out_dir, writes kpis.json and the plots, marking
    ``events`` (Events or ``(t, label)`` pairs) on them.
    """
    merged = tuple(merge_events(events))
    scored = score_run(run.t_x_s, run.x, run.t_u_s, run.u, run.setpoint, scaling,
                       limits=limits, window=window, check_rates=check_rates)
    t, x, u = scored.aligned.t_s, scored.aligned.x, scored.aligned.u
    files: tuple[pathlib.Path, ...] = ()
    if out_dir is not None:
        source = {**run.source, "check_rates": check_rates, "samples": len(t)}
        files = write_outputs(pathlib.Path(out_dir), scored.kpis, t, x, u, scaling,
                              scored.limits, run, source, merged)
    return Report(kpis=scored.kpis, t_s=t, x=x, u=u, files=files, events=merged)


def report_recording(path: pathlib.Path, scaling: Scaling, out_dir: pathlib.Path, *,
                     u_source: str = "auto", window: KpiWindow | None = None,
                     check_rates: bool = True, allow_truncated: bool = False,
                     events: Iterable[Event | tuple[float, str]] = ()) -> Report:
    """The report of the recording at path, written to out_dir (see the module docstring).

    The plots mark the ignitions and the hand-over the recording holds and ``events``
    (e.g. a scenario's fault times, ``(t, label)``). Raises KpiError or RecordingError
    for unusable data, ImportError when the MCAP reader is not installed, OSError for
    an unreadable file.
    """
    run = load_run(path, scaling, u_source, allow_truncated)
    recorded = events_from_recording(path, allow_truncated)
    return report_from_arrays(run, scaling, window=window, check_rates=check_rates,
                              out_dir=out_dir, events=merge_events(recorded, events))


def write_outputs(out: pathlib.Path, kpis: Kpis, t, x, u, scaling: Scaling,
                  limits: OperationalLimits, run: RunArrays,
                  source: Mapping[str, Any],
                  events: Sequence[Event] = ()) -> tuple[pathlib.Path, ...]:
    """DIR/kpis.json (KPIs + "source", and the events when there are any) and
    DIR/<PLOT_NAMES>.png; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    doc: dict[str, Any] = {**kpis.as_dict(), "source": dict(source)}
    if events:  # only then: a run without events keeps its kpis.json as before
        doc["events"] = [{"t_s": e.t_s, "label": e.label} for e in events]
    json_path = out / "kpis.json"
    json_path.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    figs = report_figures(kpis, t, x, u, scaling, limits, run, events, kpi_rows(kpis))
    return (json_path, *(save_figure(fig, out / f"{name}.png") for name, fig in figs.items()))


def _fmt(value: float | None, spec: str, missing: str) -> str:
    return missing if value is None else format(value, spec)


def kpi_rows(kpis: Kpis) -> list[tuple[str, str, str]]:
    """(indicator, unit, value) of the KPI table, in the order of the seed paper's Table 1."""
    rows = [
        ("Settling time (99 %)", "s", _fmt(kpis.settling_time_s, ".3f", "not settled")),
        ("Overshoot in p_CC", "%", f"{kpis.overshoot_pct:.2f}"),
        ("Constraints verification", "s",
         _fmt(kpis.constraints_verified_s, ".3f", "violated at end")
         + (" (held throughout)" if kpis.constraints_always_held else "")),
    ]
    rows += [(f"{key} static error", "%", _fmt(value, ".2f", "undefined"))
             for key, value in kpis.static_error_pct.items()]
    rows += [
        ("Settling time to final value (99 %)", "s",
         _fmt(kpis.settling_time_final_value_s, ".3f", "not settled")),
        ("IAE of p_CC", "s", f"{kpis.iae_p_cc_s:.4f}"),
        ("max omega_H", "-", f"{kpis.max_omega['omega_H']:.4f}"),
        ("max omega_O", "-", f"{kpis.max_omega['omega_O']:.4f}"),
    ]
    rows += [(f"worst violation {name} ({kpis.time_violated_s[name]:.3f} s violated)", "",
              f"{value:.4g}") for name, value in kpis.worst_violation.items() if value > 0.0]
    return rows


def format_table(kpis: Kpis) -> str:
    """The KPI table (Markdown), in the order of the seed paper's Table 1."""
    rows = kpi_rows(kpis)
    w0 = max(len(r[0]) for r in rows)
    w2 = max(len("value"), *(len(r[2]) for r in rows))
    lines = [f"| {'indicator':<{w0}} | unit | {'value':>{w2}} |",
             f"|{'-' * (w0 + 2)}|------|{'-' * (w2 + 2)}|"]
    lines += [f"| {name:<{w0}} | {unit:<4} | {value:>{w2}} |" for name, unit, value in rows]
    return "\n".join(lines)
