"""The four plots of a run's report: p_CC, mixture ratios, turbopump speeds, valve sections.

Each is drawn over the analysed run (the aligned arrays of
`lpre_plant.evaluation.scoring`) with its reference, its bounds and a marker
at the start of the analysed window; `report_figures` returns them by name
(`PLOT_NAMES`), the file stems of the report.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from lpre_plant.evaluation.figures import new_figure
from lpre_plant.evaluation.kpis import Kpis
from lpre_plant.evaluation.recorded_run import RunArrays
from lpre_plant.graph.contract import SECTION_NAMES
from lpre_plant.model.limits import OperationalLimits
from lpre_plant.model.scaling import Scaling

__all__ = ["PLOT_NAMES", "report_figures"]

PLOT_NAMES = ("p_cc", "mixture_ratios", "speeds", "sections")
_I_PCC = 2


def report_figures(kpis: Kpis, t, x, u, scaling: Scaling, limits: OperationalLimits,
                   run: RunArrays) -> dict[str, Figure]:
    """The report's figures by PLOT_NAMES: t, x, u the analysed (aligned) samples."""
    return {
        "p_cc": _plot_p_cc(kpis, t, x, run.p_cc_r_history),
        "mixture_ratios": _plot_mixture_ratios(kpis, t, x, scaling, limits),
        "speeds": _plot_speeds(kpis, t, x, limits, run.reference),
        "sections": _plot_sections(kpis, t, u, limits, run.reference),
    }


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
    p_ref = kpis.setpoint["p_CC_r"]
    band = kpis.window.settling_band_pct / 100.0 * p_ref
    fig, ax = new_figure(figsize=(8, 4))
    ax.plot(t, x[:, _I_PCC], label="p_CC")
    if history is not None and len(history[0]) > 1:  # a moving reference: draw it
        t_ref = np.append(np.maximum(history[0], t[0]), t[-1])
        p_hist = np.append(history[1], history[1][-1])
        ax.step(t_ref, p_hist, where="post", color="k", lw=0.8,
                label=f"p_CC_r ({len(history[0])} references; KPIs on the last)")
    else:
        ax.axhline(p_ref, color="k", lw=0.8, label="p_CC_r")
    ax.axhspan(p_ref - band, p_ref + band, color="g", alpha=0.15,
               label=f"+-{kpis.window.settling_band_pct:g} % band")
    if kpis.settling_time_s is not None:
        ax.axvline(kpis.settling_time_s, color="g", lw=0.8, ls="--",
                   label=f"settled {kpis.settling_time_s:.3f} s")
    return _finish_single(fig, ax, kpis, "p_CC [-]")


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
    for i, name in enumerate(("omega_H", "omega_O")):
        (line,) = ax.plot(t, x[:, i], label=name)
        ax.axhline(limits.omega_max[i], color=line.get_color(), lw=0.8, ls="--",
                   label=f"{name} max")
        if reference is not None:
            ax.axhline(reference[i], color=line.get_color(), lw=0.6, ls=":",
                       label=f"{name} reference")
    return _finish_single(fig, ax, kpis, "speed [-]")


def _plot_sections(kpis: Kpis, t, u, limits: OperationalLimits, reference):
    fig, axes = new_figure(5, 1, figsize=(8, 9), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, SECTION_NAMES, strict=True)):
        ax.plot(t, u[:, i], label=name)
        ax.axhline(limits.u_max[i], color="r", lw=0.8, ls="--", label="u_max")
        if reference is not None:
            ax.axhline(reference[12 + i], color="k", lw=0.6, ls=":", label="u_r")
    return _finish_stack(fig, axes, kpis, SECTION_NAMES)
