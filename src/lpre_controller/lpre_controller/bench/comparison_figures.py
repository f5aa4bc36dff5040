"""The comparison's figures, after the seed paper's Figs. 3-5.

p_CC tracking of MPC and the open loop at the three operating points (Fig. 3),
the mixture ratios at the nominal point (Fig. 4) and the turbopump speeds at
p_CC_r = 1.2 with MPC, PID and LQR (Fig. 5), drawn from the traces of the
comparison's runs (`RunResult.trace`), keyed by (point, controller).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from lpre_controller.bench.campaign import RunResult
from lpre_controller.bench.operating_points import HOLD_FROM_S, OPERATING_POINTS
from lpre_plant.evaluation.figures import new_figure, save_figure
from lpre_plant.model.limits import nominal_limits
from lpre_plant.model.nlss import engine_scaling
from lpre_plant.model.parameters import build_engine

__all__ = ["LABEL", "plot_mixture_ratios", "plot_p_cc", "plot_speeds"]

#: How the comparison names each controller, in its tables and figures.
LABEL = {"ol": "OL", "mpc": "MPC", "pid": "PID", "lqr": "LQR"}
_STYLE = {"ol": ("0.35", "--"), "mpc": ("tab:blue", "-"), "pid": ("tab:orange", "-"),
          "lqr": ("tab:green", "-")}

Results = Mapping[tuple[str, str], RunResult]


def _trace(r: RunResult | None):
    return None if r is None or r.trace is None else r.trace


def plot_p_cc(results: Results, path: Path) -> Path:
    fig, axes = new_figure(1, 3, figsize=(13, 4), sharex=True)
    for ax, (p, sp) in zip(axes, OPERATING_POINTS.items(), strict=True):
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
    return save_figure(fig, path)


def plot_mixture_ratios(results: Results, path: Path) -> Path:
    lim = nominal_limits()
    sc = engine_scaling(build_engine())
    sp = OPERATING_POINTS["nominal"]
    refs = {"MR_CC": sp[2], "MR_GG": sp[3], "MR_PI": sp[1]}
    bounds = {"MR_CC": lim.mr_cc, "MR_GG": lim.mr_gg, "MR_PI": lim.mr_pi}
    fig, axes = new_figure(3, 1, figsize=(8, 7.5), sharex=True)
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
    return save_figure(fig, path)


def plot_speeds(results: Results, path: Path) -> Path:
    lim = nominal_limits()
    fig, axes = new_figure(2, 1, figsize=(8, 6.5), sharex=True)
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
    return save_figure(fig, path)
