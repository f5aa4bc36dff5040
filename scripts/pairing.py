#!/usr/bin/env python3
"""The PID's pairing evidence: scripts/pairing.py prints the RGA table of docs/controllers.md.

For the 120 decentralised structures (held valve, pairing of p_CC, MR_CC, MR_GG,
MR_PI with the other four valves) at the preprocessor's reference of the
nominal, minimum (0.7) and maximum (1.2) points: the RGA diagonal and the
eigenvalues of G_p diag(1/g_ii) of the steady-state gain of the linearised f_s
(`lpre_controller.baselines.pairing`), for the PID's pairing and for the
structure whose RGA diagonal is closest to one, then the structures that are
integral-controllable at all three points. No options (one is one line, exit 2); exit 0.
"""

from __future__ import annotations

import sys

import numpy as np

from lpre_controller.baselines.pairing import best, check_structures, in_use, tracked_gain
from lpre_controller.bench.tuning import point_references
from lpre_plant.cli.arg_types import ArgumentParser
from lpre_plant.model.nlss import build_fs


def eigs(ev: np.ndarray) -> str:
    """'0.081, 1.04 +- 1.06j, 1.83': a conjugate pair once."""
    out, skip = [], False
    for k, v in enumerate(ev):
        if skip:
            skip = False
        elif abs(v.imag) > 1e-9 and k + 1 < len(ev) and np.isclose(ev[k + 1], np.conj(v)):
            out.append(f"{v.real:.3f} +- {abs(v.imag):.3f}j")
            skip = True
        else:
            out.append(f"{v.real:.3f}")
    return ", ".join(out)


def diag(d: np.ndarray) -> str:
    return ", ".join(f"{v:.3f}" for v in d)


def main() -> int:
    ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    refs, _ = point_references()
    fs = build_fs()
    gains = {name: tracked_gain(fs, ref.x_r, ref.u_r) for name, ref in refs.items()}
    checks = check_structures(gains)
    use = next(c for c in checks if c.structure == in_use())
    top = best(checks)
    print(f"pairing in use: {use.structure.label()}; closest to one of all {len(checks)}: "
          f"{top.structure.label()}  (valves of p_CC, MR_CC, MR_GG, MR_PI)\n")
    print("| point | in use: RGA diagonal | eig G diag(1/g_ii) | closest to one: RGA diagonal "
          "| eig G diag(1/g_ii) |\n|---|---|---|---|---|")
    for name in gains:
        u, b = use.points[name], top.points[name]
        print(f"| {name} | {diag(u.rga_diagonal)} | {eigs(u.eigenvalues)} "
              f"| {diag(b.rga_diagonal)} | {eigs(b.eigenvalues)} |")
    print(f"\nclosest to one: sum of ln^2 {top.distance:.2f}, integral-controllable at every "
          f"point: {top.controllable}")
    ic = [c for c in checks if c.controllable]
    print(f"\n{len(ic)} of {len(checks)} structures are integral-controllable at all three "
          f"points (by sum of ln^2 lambda_ii over the points; largest |ln lambda_ii|):\n")
    print("| rank | structure | sum ln^2 | largest abs ln | min Re eig |\n|---|---|---|---|---|")
    for k, c in enumerate(ic, 1):
        low = min(float(p.eigenvalues.real.min()) for p in c.points.values())
        mark = " (in use)" if c is use else ""
        print(f"| {k} | {c.structure.label()}{mark} | {c.distance:.2f} | {c.worst_log:.3f} "
              f"| {low:.3f} |")
    by_log = best(checks, controllable_only=True, key="worst_log")
    print(f"\nsmallest largest |ln lambda_ii| of those (ties by sum of ln^2): "
          f"{by_log.structure.label()} "
          f"({by_log.worst_log:.4f}; in use: {use.worst_log:.4f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
