"""The report of one run: its KPIs scored, DIR/kpis.json, the plots and the KPI table.

`report_recording(path, ...)` is what scripts/report.py does: read the run
from an MCAP recording (`recorded_run.load_run`), score it on the one scoring
path (`scoring.score_run`: commands held onto the state times, their
velocities checked unless check_rates is False), write DIR/kpis.json (the
KPIs and a "source" entry) and the plots of `plots.PLOT_NAMES`: the four
figures and summary.png, the page of all four with the KPI table and the events
(`RunArrays.events`, found while the recording was read: ignitions, hand-over; a
scenario's fault times given as ``events``), which every plot also marks as vertical
lines. A run whose reference moves (more than one segment of constant reference in the
analysed window, `plateaus`) is also scored per plateau (`scoring.plateaus_of`):
kpis.json gains "plateaus" (one entry per plateau) and "reference_segments", and
`format_plateau_table` is its table; the whole-run KPIs stay those against the
reference in force at the end, and a run with one reference writes what it wrote before.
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

from lpre_plant.evaluation.events import Event, merge_events
from lpre_plant.evaluation.figures import save_figure
from lpre_plant.evaluation.kpis import Kpis, KpiWindow
from lpre_plant.evaluation.plateaus import PlateauKpis
from lpre_plant.evaluation.plots import report_figures
from lpre_plant.evaluation.recorded_run import RunArrays, load_run
from lpre_plant.evaluation.scoring import PlateauScores, plateaus_of, score_run
from lpre_plant.model.limits import OperationalLimits
from lpre_plant.model.scaling import Scaling

__all__ = [
    "Report",
    "format_plateau_table",
    "format_table",
    "kpi_rows",
    "kpis_document",
    "report_from_arrays",
    "report_recording",
    "write_outputs",
]


@dataclass(frozen=True)
class Report:
    """The KPIs, the aligned arrays they came from and the files written; plateau_scores
    when the run's reference moves (None for one reference or no reference history)."""

    kpis: Kpis
    t_s: np.ndarray
    x: np.ndarray
    u: np.ndarray
    files: tuple[pathlib.Path, ...]
    events: tuple[Event, ...] = ()
    plateau_scores: PlateauScores | None = None

    @property
    def plateaus(self) -> tuple[PlateauKpis, ...]:
        """The KPIs of each plateau (none for a run with one reference)."""
        return () if self.plateau_scores is None else self.plateau_scores.plateaus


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
    ``events`` (Events or ``(t, label)`` pairs) and the run's own `RunArrays.events`
    on them. A run whose reference history has more than one segment in the analysed
    window is scored per plateau too (`Report.plateau_scores`).
    """
    merged = tuple(merge_events(run.events, events))
    scored = score_run(run.t_x_s, run.x, run.t_u_s, run.u, run.setpoint, scaling,
                       limits=limits, window=window, check_rates=check_rates)
    t, x, u = scored.aligned.t_s, scored.aligned.x, scored.aligned.u
    plateau_scores = None
    if run.reference_history is not None:
        history = run.reference_history
        found = plateaus_of(scored.aligned, history.t_s, history.setpoint, scaling,
                            limits=scored.limits, window=window)
        plateau_scores = found if found.moving else None
    files: tuple[pathlib.Path, ...] = ()
    if out_dir is not None:
        source = {**run.source, "check_rates": check_rates, "samples": len(t)}
        files = write_outputs(pathlib.Path(out_dir), scored.kpis, t, x, u, scaling,
                              scored.limits, run, source, merged, plateau_scores)
    return Report(kpis=scored.kpis, t_s=t, x=x, u=u, files=files, events=merged,
                  plateau_scores=plateau_scores)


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
    return report_from_arrays(run, scaling, window=window, check_rates=check_rates,
                              out_dir=out_dir, events=events)


def write_outputs(out: pathlib.Path, kpis: Kpis, t, x, u, scaling: Scaling,
                  limits: OperationalLimits, run: RunArrays,
                  source: Mapping[str, Any],
                  events: Sequence[Event] = (),
                  plateau_scores: PlateauScores | None = None) -> tuple[pathlib.Path, ...]:
    """DIR/kpis.json (KPIs + "source", the events when there are any, the plateaus
    when the reference moves) and DIR/<PLOT_NAMES>.png; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    doc = kpis_document(kpis, source, events, plateau_scores)
    json_path = out / "kpis.json"
    json_path.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    figs = report_figures(kpis, t, x, u, scaling, limits, run, events, kpi_rows(kpis))
    return (json_path, *(save_figure(fig, out / f"{name}.png") for name, fig in figs.items()))


def kpis_document(kpis: Kpis, source: Mapping[str, Any], events: Sequence[Event] = (),
                  plateau_scores: PlateauScores | None = None) -> dict[str, Any]:
    """What kpis.json holds: the KPIs, "source", "events" when there are any, and
    "reference_segments" and "plateaus" when the reference moves."""
    doc: dict[str, Any] = {**kpis.as_dict(), "source": dict(source)}
    if events:  # only then: a run without events keeps its kpis.json as before
        doc["events"] = [{"t_s": e.t_s, "label": e.label} for e in events]
    if plateau_scores is not None and plateau_scores.moving:  # likewise
        doc["reference_segments"] = _segments_doc(plateau_scores)
        doc["plateaus"] = [p.as_dict() for p in plateau_scores.plateaus]
    return doc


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


def _segments_doc(scores: PlateauScores) -> dict[str, Any]:
    """How the run was cut: segments of constant reference, plateaus, the time between."""
    plateau_s = sum(p.t_to_s - p.t_from_s for p in scores.plateaus)
    return {"count": len(scores.segments), "plateaus": len(scores.plateaus),
            "min_plateau_s": scores.min_length_s,
            "between_plateaus_s": sum(s.duration_s for s in scores.segments) - plateau_s}


def _limits_cell(p: PlateauKpis) -> str:
    if p.constraints_held:
        return "held"
    return ", ".join(f"{name} {p.time_violated_s[name]:.3f} s" for name in p.worst_violation)


#: Columns of the plateau table: (header, cell of a plateau).
_PLATEAU_COLUMNS = (
    ("plateau [s]", lambda p: f"{p.t_from_s:.3f}-{p.t_to_s:.3f}"),
    ("p_CC_r", lambda p: f"{p.setpoint['p_CC_r']:.4f}"),
    ("MR_PI_r / MR_CC_r / MR_GG_r", lambda p: " / ".join(
        f"{p.setpoint[k]:.4f}" for k in ("MR_PI_r", "MR_CC_r", "MR_GG_r"))),
    ("settling [s]", lambda p: _fmt(p.settling_from_start_s, ".3f", "not settled")),
    ("overshoot [%]", lambda p: f"{p.overshoot_pct:.2f} ({p.overshoot_direction})"),
    ("p_CC / MR_CC / MR_GG / MR_PI static error [%]", lambda p: " / ".join(
        _fmt(v, ".3f", "undefined") for v in p.static_error_pct.values())),
    ("limits", _limits_cell),
    ("max omega_H / omega_O", lambda p: f"{p.max_omega['omega_H']:.4f} / "
                                        f"{p.max_omega['omega_O']:.4f}"),
)


def format_plateau_table(plateaus: Sequence[PlateauKpis]) -> str:
    """The per-plateau table (Markdown): each plateau's span, references, settling from
    its start, overshoot, static errors over its last window, limits and highest speeds."""
    rows = [[cell(p) for _, cell in _PLATEAU_COLUMNS] for p in plateaus]
    heads = [head for head, _ in _PLATEAU_COLUMNS]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(heads)]
    lines = ["| " + " | ".join(h.ljust(w) for h, w in zip(heads, widths, strict=True)) + " |",
             "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    lines += ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) + " |"
              for r in rows]
    return "\n".join(lines)
