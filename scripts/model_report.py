#!/usr/bin/env python3
"""Model report: the open-loop start-up picture and the level-to-level mismatch.

Prints the mismatch tables of docs/model.md and writes
docs/img/open_loop_startup.png. Usage: scripts/model_report.py [--out DIR]
"""

from __future__ import annotations

import argparse
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lpre_plant.model.limits import nominal_limits  # noqa: E402
from lpre_plant.model.mismatch import (  # noqa: E402
    equilibrium_for_sections,
    gap,
    plant_equilibrium,
    simulate_nlss,
)
from lpre_plant.model.nlss import build_fc, build_fs  # noqa: E402
from lpre_plant.model.open_loop_run import PLANT_TICK_S, run_open_loop  # noqa: E402
from lpre_plant.model.plant import build_plant  # noqa: E402
from lpre_plant.model.scaling import mixture_ratios  # noqa: E402

CONTROL_DT = 0.01


def throttle_sections(level: float) -> np.ndarray:
    """Sections of the f_c reference for p_CC_r = level (preprocessor if available)."""
    try:
        from lpre_preproc.equilibrium import build_preprocessor

        return build_preprocessor().solve((level, 5.25, 6.0, 1.0)).u_r
    except Exception:  # noqa: BLE001 - fall back to a fixed throttle line
        return 1.0 + (level - 1.0) * np.array([2.0, 2.0, 2.5, 2.0, 0.3])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/img", help="folder for the PNG")
    args = ap.parse_args()
    fc, fs = build_fc(), build_fs()
    plant = build_plant()
    run = run_open_loop(plant, 3.0)
    mr = np.array(mixture_ratios(run.x * plant.scaling.x_nominal)).T

    # --- the picture -----------------------------------------------------------
    lim = nominal_limits()
    fig, ax = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    ax[0].plot(run.t, run.x[:, 2], label="p_CC")
    ax[0].axhline(1.0, color="k", lw=0.5)
    ax[0].set_ylabel("p_CC [-]")
    ax[1].plot(run.t, run.x[:, 0], label="omega_H")
    ax[1].plot(run.t, run.x[:, 1], label="omega_O")
    ax[1].axhline(lim.omega_max[0], color="r", ls="--", lw=0.8, label="speed limit")
    ax[1].set_ylabel("speed [-]")
    for i, (name, ref, bounds) in enumerate(
        (("MR_CC", 6.0, lim.mr_cc), ("MR_GG", 1.0, lim.mr_gg), ("MR_PI", 5.25, lim.mr_pi))
    ):
        line, = ax[2].plot(run.t, mr[:, i] / ref, label=f"{name} / {ref}")
        for b in bounds:
            ax[2].axhline(b / ref, color=line.get_color(), ls=":", lw=0.8)
    ax[2].set_ylim(0.6, 1.3)
    ax[2].set_ylabel("MR / reference [-]")
    ax[2].set_xlabel("time since start command [s]")
    for a in ax:
        a.axvline(1.5, color="grey", ls="--", lw=0.8)
        a.legend(loc="lower right", fontsize=8)
        a.grid(alpha=0.3)
    fig.suptitle("Open-loop start-up of the plant (nominal sequence and command)")
    fig.tight_layout()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "open_loop_startup.png", dpi=110)
    print(f"wrote {out / 'open_loop_startup.png'}")
    k15 = int(np.argmin(np.abs(run.t - 1.5)))
    print(f"\nstate at 1.5 s: p_CC {run.x[k15, 2]:.3f}, omega {run.x[k15, 0]:.3f}/"
          f"{run.x[k15, 1]:.3f}, MR_CC/GG/PI {mr[k15, 0]:.3f}/{mr[k15, 1]:.3f}/{mr[k15, 2]:.3f}")
    print(f"state at 3.0 s: p_CC {run.x[-1, 2]:.4f}, omega {run.x[-1, 0]:.4f}/"
          f"{run.x[-1, 1]:.4f}, MR_CC/GG/PI {mr[-1, 0]:.4f}/{mr[-1, 1]:.4f}/{mr[-1, 2]:.4f}")

    # --- along the start-up: f_c and f_s from the plant state at 1.5 s ----------
    stride = int(round(CONTROL_DT / PLANT_TICK_S))
    sel = slice(k15 + stride, len(run.t), stride)
    t = run.t[sel]
    u = run.u[k15 + 1 : len(run.t) : stride][: len(t)]
    x_fc = simulate_nlss(fc, run.x[k15], t, u, CONTROL_DT)
    x_fs = simulate_nlss(fs, run.x[k15], t, u, CONTROL_DT)
    print("\nalong the start-up, 1.5-3 s (max |difference|, % of nominal):")
    print("| step | mass flows | other states | worst state |")
    print("|---|---|---|---|")
    for name, a, b in (("plant -> f_c", run.x[sel], x_fc), ("f_c -> f_s", x_fc, x_fs)):
        g = gap(a, b)
        print(f"| {name} | {100 * g.flows:.1f} | {100 * g.others:.1f} | {g.worst_state} |")

    # --- at equilibrium across the operating range -------------------------------
    print("\nat equilibrium, same sections (max |difference|, % of nominal):")
    print("| p_CC_r | plant->f_c flows | plant->f_c others | f_c->f_s flows | f_c->f_s others |")
    print("|---|---|---|---|---|")
    for level in (0.7, 0.85, 1.0, 1.1, 1.2):
        u_r = throttle_sections(level)
        x_c = equilibrium_for_sections(fc, u_r)
        x_s = equilibrium_for_sections(fs, u_r, x0=x_c)
        x_p = plant_equilibrium(plant, u_r)
        g1, g2 = gap(x_p, x_c), gap(x_c, x_s)
        print(f"| {level:.2f} | {100 * g1.flows:.2f} | {100 * g1.others:.2f} | "
              f"{100 * g2.flows:.2f} | {100 * g2.others:.2f} |")


if __name__ == "__main__":
    main()
