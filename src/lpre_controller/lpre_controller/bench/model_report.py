"""The model report: the open-loop start-up picture and the level-to-level mismatch.

`model_report(out)` draws the plant's nominal open-loop start-up (p_CC, the
turbopump speeds, the mixture ratios against their limits) into
out/open_loop_startup.png and yields the lines of docs/model.md's mismatch
tables: the plant, f_c and f_s along the start-up (1.5 s to 3 s, the same
commands) and at equilibrium across the operating range (the same sections).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from lpre_controller.bench.operating_points import NOMINAL_SETPOINT, RUN_END_S, RUN_START_S
from lpre_plant.model.limits import nominal_limits
from lpre_plant.model.mismatch import (
    equilibrium_for_sections,
    gap,
    plant_equilibrium,
    simulate_nlss,
)
from lpre_plant.model.nlss import build_fc, build_fs
from lpre_plant.model.open_loop_run import PLANT_TICK_S, run_open_loop
from lpre_plant.model.plant import build_plant
from lpre_plant.model.scaling import mixture_ratios
from lpre_preproc.errors import SetpointError

__all__ = ["FIGURE_NAME", "LEVELS", "throttle_sections", "plot_open_loop_startup",
           "model_report"]

CONTROL_DT = 0.01
FIGURE_NAME = "open_loop_startup.png"
#: The p_CC_r levels of the equilibrium table.
LEVELS = (0.7, 0.85, 1.0, 1.1, 1.2)
_P_CC, _MR_PI, _MR_CC, _MR_GG = NOMINAL_SETPOINT


def throttle_sections(level: float) -> np.ndarray:
    """Sections of the f_c reference for p_CC_r = level (the preprocessor's; a fixed
    throttle line where it refuses the level)."""
    from lpre_preproc.equilibrium import build_preprocessor

    try:
        return build_preprocessor().solve((level, _MR_PI, _MR_CC, _MR_GG)).u_r
    except SetpointError:
        return 1.0 + (level - 1.0) * np.array([2.0, 2.0, 2.5, 2.0, 0.3])


def plot_open_loop_startup(run: Any, mr: np.ndarray, out: Path) -> Path:
    """out/FIGURE_NAME: p_CC, speeds and mixture ratios / reference of an open-loop run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lim = nominal_limits()
    fig, ax = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    ax[0].plot(run.t, run.x[:, 2], label="p_CC")
    ax[0].axhline(_P_CC, color="k", lw=0.5)
    ax[0].set_ylabel("p_CC [-]")
    ax[1].plot(run.t, run.x[:, 0], label="omega_H")
    ax[1].plot(run.t, run.x[:, 1], label="omega_O")
    ax[1].axhline(lim.omega_max[0], color="r", ls="--", lw=0.8, label="speed limit")
    ax[1].set_ylabel("speed [-]")
    for i, (name, ref, bounds) in enumerate(
        (("MR_CC", _MR_CC, lim.mr_cc), ("MR_GG", _MR_GG, lim.mr_gg), ("MR_PI", _MR_PI, lim.mr_pi))
    ):
        line, = ax[2].plot(run.t, mr[:, i] / ref, label=f"{name} / {ref}")
        for b in bounds:
            ax[2].axhline(b / ref, color=line.get_color(), ls=":", lw=0.8)
    ax[2].set_ylim(0.6, 1.3)
    ax[2].set_ylabel("MR / reference [-]")
    ax[2].set_xlabel("time since start command [s]")
    for a in ax:
        a.axvline(RUN_START_S, color="grey", ls="--", lw=0.8)
        a.legend(loc="lower right", fontsize=8)
        a.grid(alpha=0.3)
    fig.suptitle("Open-loop start-up of the plant (nominal sequence and command)")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / FIGURE_NAME
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def model_report(out: Path) -> Iterator[str]:
    """Draw the picture into `out`, then the report's lines (module docstring)."""
    fc, fs = build_fc(), build_fs()
    plant = build_plant()
    run = run_open_loop(plant, RUN_END_S)
    mr = np.array(mixture_ratios(run.x * plant.scaling.x_nominal)).T
    yield f"wrote {plot_open_loop_startup(run, mr, out)}"
    k15 = int(np.argmin(np.abs(run.t - RUN_START_S)))
    yield (f"\nstate at 1.5 s: p_CC {run.x[k15, 2]:.3f}, omega {run.x[k15, 0]:.3f}/"
           f"{run.x[k15, 1]:.3f}, MR_CC/GG/PI {mr[k15, 0]:.3f}/{mr[k15, 1]:.3f}/"
           f"{mr[k15, 2]:.3f}")
    yield (f"state at 3.0 s: p_CC {run.x[-1, 2]:.4f}, omega {run.x[-1, 0]:.4f}/"
           f"{run.x[-1, 1]:.4f}, MR_CC/GG/PI {mr[-1, 0]:.4f}/{mr[-1, 1]:.4f}/{mr[-1, 2]:.4f}")

    # along the start-up: f_c and f_s from the plant state at 1.5 s
    stride = int(round(CONTROL_DT / PLANT_TICK_S))
    sel = slice(k15 + stride, len(run.t), stride)
    t = run.t[sel]
    u = run.u[k15 + 1 : len(run.t) : stride][: len(t)]
    x_fc = simulate_nlss(fc, run.x[k15], t, u, CONTROL_DT)
    x_fs = simulate_nlss(fs, run.x[k15], t, u, CONTROL_DT)
    yield "\nalong the start-up, 1.5-3 s (max |difference|, % of nominal):"
    yield "| step | mass flows | other states | worst state |"
    yield "|---|---|---|---|"
    for name, a, b in (("plant -> f_c", run.x[sel], x_fc), ("f_c -> f_s", x_fc, x_fs)):
        g = gap(a, b)
        yield f"| {name} | {100 * g.flows:.1f} | {100 * g.others:.1f} | {g.worst_state} |"

    # at equilibrium across the operating range
    yield "\nat equilibrium, same sections (max |difference|, % of nominal):"
    yield "| p_CC_r | plant->f_c flows | plant->f_c others | f_c->f_s flows | f_c->f_s others |"
    yield "|---|---|---|---|---|"
    for level in LEVELS:
        u_r = throttle_sections(level)
        x_c = equilibrium_for_sections(fc, u_r)
        x_s = equilibrium_for_sections(fs, u_r, x0=x_c)
        x_p = plant_equilibrium(plant, u_r)
        g1, g2 = gap(x_p, x_c), gap(x_c, x_s)
        yield (f"| {level:.2f} | {100 * g1.flows:.2f} | {100 * g1.others:.2f} | "
               f"{100 * g2.flows:.2f} | {100 * g2.others:.2f} |")
