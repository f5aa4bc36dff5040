"""The plots of a run's report: p_CC, mixture ratios, turbopump speeds, valve sections, and
a summary page of the four with the KPI table and the events.

Each is drawn over the analysed run (the aligned arrays of
`lpre_plant.evaluation.scoring`) with its reference, its bounds, a marker at the start
of the analysed window and the run's events (`lpre_plant.evaluation.events`: ignitions,
hand-over, scenario faults) inside the plotted span as labelled vertical lines;
`report_figures` returns them by name (`PLOT_NAMES`), the file stems of the report.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.transforms import blended_transform_factory

from lpre_plant.evaluation.events import Event
from lpre_plant.evaluation.figures import new_figure
from lpre_plant.evaluation.kpis import Kpis
from lpre_plant.evaluation.recorded_run import RunArrays
from lpre_plant.graph.contract import SECTION_NAMES
from lpre_plant.model.limits import OperationalLimits
from lpre_plant.model.scaling import Scaling

__all__ = ["PLOT_NAMES", "report_figures"]

PLOT_NAMES = ("p_cc", "mixture_ratios", "speeds", "sections", "summary")
_I_PCC = 2
#: The colour of the event lines (magenta: no series of the plots uses it).
_EVENT_COLOUR = "m"


def report_figures(kpis: Kpis, t, x, u, scaling: Scaling, limits: OperationalLimits,
                   run: RunArrays, events: Sequence[Event] = (),
                   table_rows: Sequence[tuple[str, str, str]] = ()) -> dict[str, Figure]:
    """The report's figures by PLOT_NAMES: t, x, u the analysed (aligned) samples; events
    drawn where they fall inside [t[0], t[-1]]; table_rows (indicator, unit, value) the
    summary page's KPI table."""
    shown = visible_events(events, t)
    figs = {
        "p_cc": _plot_p_cc(kpis, t, x, run.p_cc_r_history),
        "mixture_ratios": _plot_mixture_ratios(kpis, t, x, scaling, limits),
        "speeds": _plot_speeds(kpis, t, x, limits, run.reference),
        "sections": _plot_sections(kpis, t, u, limits, run.reference),
    }
    for fig in figs.values():
        axes = fig.get_axes()
        for i, ax in enumerate(axes):
            mark_events(ax, shown, labels=i == 0)
    figs["summary"] = summary_figure(kpis, t, x, u, scaling, limits, run, events, table_rows)
    return figs


def visible_events(events: Sequence[Event], t) -> list[Event]:
    """The events inside the plotted span [t[0], t[-1]] (none for an empty t)."""
    if len(t) == 0:
        return []
    return [e for e in events if float(t[0]) <= e.t_s <= float(t[-1])]


def mark_events(ax, events: Sequence[Event], labels: bool = True) -> None:
    """A vertical line per event; with labels, its label along it at the top of the axes."""
    where = blended_transform_factory(ax.transData, ax.transAxes)
    for event in events:
        ax.axvline(event.t_s, color=_EVENT_COLOUR, lw=0.8, ls="-.")
        if labels:
            ax.text(event.t_s, 0.98, f" {event.label}", transform=where, rotation=90,
                    va="top", ha="right", fontsize=7, color=_EVENT_COLOUR)


def _mark_window(ax, kpis: Kpis) -> None:
    ax.axvline(kpis.t_first_s, color="0.6", lw=0.8, ls=":")
    ax.grid(True, lw=0.3)


def _finish_single(fig, ax, kpis: Kpis, ylabel: str):
    """Window marker, labels and legend of a one-axes time plot."""
    _mark_window(ax, kpis)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.legend(loc="lower right", fontsize=8)
    return fig


def _finish_stack(fig, axes, kpis: Kpis, ylabels: Sequence[str]):
    """Window markers, labels and legends of stacked time plots sharing t."""
    for ax, ylabel in zip(axes, ylabels, strict=True):
        ax.set_ylabel(ylabel)
        _mark_window(ax, kpis)
        ax.legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("t [s]")
    return fig


def _plot_p_cc(kpis: Kpis, t, x, history=None):
    fig, ax = new_figure(figsize=(8, 4))
    _draw_p_cc(ax, kpis, t, x, history)
    return _finish_single(fig, ax, kpis, "p_CC [-]")


def _draw_p_cc(ax, kpis: Kpis, t, x, history=None) -> None:
    p_ref = kpis.setpoint["p_CC_r"]
    band = kpis.window.settling_band_pct / 100.0 * p_ref
    ax.plot(t, x[:, _I_PCC], label="p_CC")
    # a reference re-stamped with the value it had is the same reference (plateaus.py)
    moves = 0 if history is None else int(np.count_nonzero(np.diff(history[1])))
    if history is not None and moves > 0:  # a moving reference: draw it
        t_ref = np.append(np.maximum(history[0], t[0]), t[-1])
        p_hist = np.append(history[1], history[1][-1])
        ax.step(t_ref, p_hist, where="post", color="k", lw=0.8,
                label=f"p_CC_r ({moves + 1} values; whole-run KPIs on the last)")
    else:
        ax.axhline(p_ref, color="k", lw=0.8, label="p_CC_r")
    ax.axhspan(p_ref - band, p_ref + band, color="g", alpha=0.15,
               label=f"+-{kpis.window.settling_band_pct:g} % band")
    if kpis.settling_time_s is not None:
        ax.axvline(kpis.settling_time_s, color="g", lw=0.8, ls="--",
                   label=f"settled {kpis.settling_time_s:.3f} s")


def _plot_mixture_ratios(kpis: Kpis, t, x, scaling: Scaling, limits: OperationalLimits):
    mrs = dict(zip(("MR_CC", "MR_GG", "MR_PI"), scaling.mixture_ratios(x), strict=True))
    bounds = {"MR_CC": limits.mr_cc, "MR_GG": limits.mr_gg, "MR_PI": limits.mr_pi}
    fig, axes = new_figure(3, 1, figsize=(8, 7), sharex=True)
    for ax, (name, mr) in zip(axes, mrs.items(), strict=True):
        lo, hi = bounds[name]
        ax.plot(t, mr, label=name)
        ax.axhline(kpis.setpoint[f"{name}_r"], color="k", lw=0.8, label="reference")
        ax.axhline(lo, color="r", lw=0.8, ls="--", label="bounds")
        ax.axhline(hi, color="r", lw=0.8, ls="--")
        ax.set_ylim(0.5 * lo, 1.5 * hi)  # MRs are meaningless at the tiny early flows
    return _finish_stack(fig, axes, kpis, tuple(mrs))


def _plot_speeds(kpis: Kpis, t, x, limits: OperationalLimits, reference):
    fig, ax = new_figure(figsize=(8, 4))
    _draw_speeds(ax, t, x, limits, reference)
    return _finish_single(fig, ax, kpis, "speed [-]")


def _draw_speeds(ax, t, x, limits: OperationalLimits, reference) -> None:
    for i, name in enumerate(("omega_H", "omega_O")):
        (line,) = ax.plot(t, x[:, i], label=name)
        ax.axhline(limits.omega_max[i], color=line.get_color(), lw=0.8, ls="--",
                   label=f"{name} max")
        if reference is not None:
            ax.axhline(reference[i], color=line.get_color(), lw=0.6, ls=":",
                       label=f"{name} reference")


def _plot_sections(kpis: Kpis, t, u, limits: OperationalLimits, reference):
    fig, axes = new_figure(5, 1, figsize=(8, 9), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, SECTION_NAMES, strict=True)):
        ax.plot(t, u[:, i], label=name)
        ax.axhline(limits.u_max[i], color="r", lw=0.8, ls="--", label="u_max")
        if reference is not None:
            ax.axhline(reference[12 + i], color="k", lw=0.6, ls=":", label="u_r")
    return _finish_stack(fig, axes, kpis, SECTION_NAMES)


def summary_figure(kpis: Kpis, t, x, u, scaling: Scaling, limits: OperationalLimits,
                   run: RunArrays, events: Sequence[Event] = (),
                   table_rows: Sequence[tuple[str, str, str]] = ()) -> Figure:
    """One page per run: p_CC with its band, the mixture ratios' deviation from their
    references, the speeds with their limits and the sections relative to u_max on the
    left; the KPI table and every event (those outside the plotted span too) on the
    right."""
    fig = Figure(figsize=(14, 10))
    grid = fig.add_gridspec(4, 2, width_ratios=(1.6, 1.0))
    axes = [fig.add_subplot(grid[0, 0])]
    axes += [fig.add_subplot(grid[i, 0], sharex=axes[0]) for i in range(1, 4)]
    _draw_p_cc(axes[0], kpis, t, x, run.p_cc_r_history)
    mrs = dict(zip(("MR_CC", "MR_GG", "MR_PI"), scaling.mixture_ratios(x), strict=True))
    for name, mr in mrs.items():
        ref = kpis.setpoint[f"{name}_r"]
        axes[1].plot(t, 100.0 * (np.asarray(mr) / ref - 1.0), label=name)
    axes[1].axhline(0.0, color="k", lw=0.8)
    # +-10 %: the start of the window (MRs of the ignition transient) would flatten the
    # rest; the bounds are on mixture_ratios.png (they lie 10 to 33 % off the references)
    axes[1].set_ylim(-10.0, 10.0)
    _draw_speeds(axes[2], t, x, limits, run.reference)
    for i, name in enumerate(SECTION_NAMES):
        axes[3].plot(t, u[:, i] / limits.u_max[i], label=name)
    axes[3].axhline(1.0, color="r", lw=0.8, ls="--", label="u_max")
    shown = visible_events(events, t)
    ylabels = ("p_CC [-]", "MR / MR_r - 1 [%]", "speed [-]", "u / u_max [-]")
    for i, (ax, ylabel) in enumerate(zip(axes, ylabels, strict=True)):
        ax.set_ylabel(ylabel)
        _mark_window(ax, kpis)
        mark_events(ax, shown, labels=i == 0)
        ax.legend(loc="lower right", fontsize=7, ncol=2)
    axes[-1].set_xlabel("t [s]")
    side = fig.add_subplot(grid[:, 1])
    side.axis("off")
    lines = [f"{name}: {value} {unit}".rstrip() for name, unit, value in table_rows]
    lines += ["", "events:"]
    lines += [f"  {e.t_s:.3f} s  {e.label}" for e in events] or ["  none recorded"]
    side.text(0.0, 1.0, "\n".join(lines), va="top", ha="left", family="monospace",
              fontsize=8, transform=side.transAxes)
    side.set_title("KPIs (seed paper, Table 1 order)", loc="left", fontsize=10)
    return fig
