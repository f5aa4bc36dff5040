#!/usr/bin/env python3
"""Benchmark the MPC's 10 ms step: the fast (DAQP) path, with the IPOPT path as a ratio.

A start-up's worth of steps (150, from 1.5 s to 3 s) is driven in closed loop
on the ZOH linear model of f_s (default) or on f_s itself (--plant fs,
integrated with a stiff BDF solver between steps), from a perturbed initial
state. Each timed step is the whole `MPCController.step`: read the state,
solve, return the command. The IPOPT reference path is timed in the same run
on the same states (every --ipopt-every steps, after the fast repeats). Figures: median, 99th
percentile and maximum [ms], of the wall time and of the process's CPU time
(which time spent by other processes on a shared machine does not inflate);
the targets are median <= 0.5 ms, p99 <= 2 ms.

    python scripts/bench_mpc.py                 # print the table
    python scripts/bench_mpc.py --write-docs    # also update docs/benchmarks.md, "MPC"
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
for _pkg in ("lpre_plant", "lpre_controller", "lpre_preproc"):
    _path = str(REPO / "src" / _pkg)
    if _path not in sys.path:
        sys.path.insert(0, _path)

from lpre_controller.mpc.robust_mpc import build_mpc  # noqa: E402
from lpre_controller.settings import MPCSettings, SolverPath  # noqa: E402
from lpre_plant.model.nlss import build_fs  # noqa: E402

DT_S = 0.01
T0_S, T1_S = 1.5, 3.0


def _plant_step(kind: str, model, lin, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    if kind == "linear":
        return lin.x_r + lin.a_d @ (x - lin.x_r) + lin.b_d @ (u - lin.u_r)
    from scipy.integrate import solve_ivp

    sol = solve_ivp(lambda _t, xx: model.rhs(xx, u), (0.0, DT_S), x, method="BDF",
                    jac=lambda _t, xx: model.jacobians(xx, u)[0], rtol=1e-8, atol=1e-10)
    if not sol.success:
        raise RuntimeError(f"plant integration failed: {sol.message}")
    return sol.y[:, -1]


def run(plant: str, seed: int, perturbation: float, ipopt_every: int, repeats: int) -> dict:
    """Closed-loop runs of the fast path, then the IPOPT path on the first run's states.

    The IPOPT solves are timed after the fast repeats, on the recorded states,
    integral states and previous commands, so that neither path's timing is
    disturbed by the other's memory traffic.
    """
    model = build_fs()
    mpc = build_mpc(model, MPCSettings(solver=SolverPath.DAQP))
    lin = mpc.problem.lin
    n_steps = round((T1_S - T0_S) / DT_S)
    fast_ms: list[float] = []
    fast_cpu_ms: list[float] = []
    per_repeat: list[tuple[float, float]] = []
    paths: Counter = Counter()
    record: list[tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]] = []
    x = lin.x_r
    for rep in range(repeats):
        rng = np.random.default_rng(seed)
        mpc.reset(lin.x_r, lin.u_r, lin.u_r)
        x = lin.x_r * (1.0 + perturbation * rng.uniform(-1.0, 1.0, lin.x_r.size))
        times = []
        for k in range(n_steps):
            t = T0_S + k * DT_S
            z0, u_prev = mpc.integral_state, mpc.u_prev
            c0 = time.process_time()
            t0 = time.perf_counter()
            u, status = mpc.step(x, t)
            times.append((time.perf_counter() - t0) * 1e3)
            fast_cpu_ms.append((time.process_time() - c0) * 1e3)
            if rep == 0:
                paths[status.solver_path.split("(")[0]] += 1
                record.append((t, x.copy(), z0, u_prev, u.copy(), times[-1]))
            x = _plant_step(plant, model, lin, x, u)
        fast_ms.extend(times)
        per_repeat.append((float(np.median(times)), float(np.percentile(times, 99))))
    ipopt_ms: list[float] = []
    ipopt_fast_ms: list[float] = []
    max_err = 0.0
    if ipopt_every > 0:
        mpc.reference_solver()  # build the NLP before timing
        for k, (t, xk, z0, u_prev, u, t_fast) in enumerate(record):
            if k % ipopt_every:
                continue
            t1 = time.perf_counter()
            ref = mpc.solve(xk, SolverPath.IPOPT, z0=z0, u_prev=u_prev)
            ipopt_ms.append((time.perf_counter() - t1) * 1e3)
            ipopt_fast_ms.append(t_fast)
            if not ref.success:
                raise RuntimeError(f"IPOPT failed at t = {t:.2f} s: {ref.status_text}")
            max_err = max(max_err, float(np.max(np.abs(ref.first_move + lin.u_r - u))))
    return {
        "fast_ms": np.array(fast_ms), "fast_cpu_ms": np.array(fast_cpu_ms),
        "per_repeat": per_repeat, "paths": paths,
        "ipopt_ms": np.array(ipopt_ms), "ipopt_fast_ms": np.array(ipopt_fast_ms),
        "max_first_move_diff": max_err, "n_steps": n_steps,
        "final_error": float(np.max(np.abs(x - lin.x_r))),
    }


def report(res: dict, args: argparse.Namespace, command: str, with_header: bool = True) -> str:
    f = res["fast_ms"]
    fc = res["fast_cpu_ms"]
    ip = res["ipopt_ms"]
    header = [
        f"Command: `{command}` ({time.strftime('%Y-%m-%d')})",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}; load average (1, 5, 15 min) at the end "
        f"{', '.join(f'{v:.2f}' for v in os.getloadavg())}: other sessions share it.",
    ]
    lines = (header if with_header else []) + [
        f"Run: {res['n_steps']} steps of 10 ms (t = {T0_S} to {T1_S} s) on the "
        f"{args.plant} plant from x_r (1 + {args.perturbation} U(-1, 1)) (seed {args.seed}), "
        f"{args.repeats} repeats; final max |x - x_r| = {res['final_error']:.2e}.",
        "",
        "| path | steps timed | median [ms] | p99 [ms] | max [ms] |",
        "|---|---|---|---|---|",
        f"| fast (DAQP), whole `step`, wall | {f.size} | {np.median(f):.3f} | "
        f"{np.percentile(f, 99):.3f} | {np.max(f):.3f} |",
        f"| fast (DAQP), whole `step`, CPU time of the process | {fc.size} | "
        f"{np.median(fc):.3f} | {np.percentile(fc, 99):.3f} | {np.max(fc):.3f} |",
    ]
    if ip.size:
        lines.append(f"| reference (IPOPT), `solve` | {ip.size} | {np.median(ip):.1f} | "
                     f"{np.percentile(ip, 99):.1f} | {np.max(ip):.1f} |")
    lines.append("")
    gap = np.percentile(f, 99) - np.percentile(fc, 99)
    if gap > 0.5:
        lines.append(f"The wall-time p99 exceeds the CPU-time p99 by {gap:.1f} ms: steps during "
                     "which the process was preempted by other work (the scheduler tick is a "
                     "few ms); the CPU time is the controller's own cost.")
    per = ", ".join(f"{m:.3f}/{p:.3f}" for m, p in res["per_repeat"])
    lines.append(f"Fast path median/p99 per repeat [ms]: {per}. "
                 f"Targets: median <= 0.5 ms, p99 <= 2 ms.")
    if ip.size:
        ratio = np.median(ip) / np.median(res["ipopt_fast_ms"])
        lines.append(f"IPOPT / fast, ratio of medians on the same steps: {ratio:.0f}x; "
                     f"largest first-move difference {res['max_first_move_diff']:.1e}.")
    paths = ", ".join(f"{k}: {v}" for k, v in sorted(res["paths"].items()))
    lines.append(f"Fast-path regimes over the first repeat: {paths} (daqp: one QP; "
                 "daqp+mu: terminal ellipsoid met by the multiplier step; daqp+slack: "
                 "terminal slack positive; ipopt: fallback).")
    return "\n".join(lines)


def write_docs(text: str, path: Path) -> None:
    """Replace (or append) the '## MPC' section of docs/benchmarks.md; other sections stay."""
    section = f"## MPC\n\n{text}\n"
    old = path.read_text() if path.exists() else "# Benchmarks\n"
    pattern = re.compile(r"^## MPC\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(old):
        new = pattern.sub(lambda _m: section + "\n", old, count=1).rstrip("\n") + "\n"
    else:
        new = old.rstrip("\n") + "\n\n" + section
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(new)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--plant", choices=("linear", "fs", "both"), default="linear",
                        help="plant between steps: ZOH linear model, f_s, or both runs "
                             "(IPOPT timed on the first)")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--perturbation", type=float, default=0.05,
                        help="relative size of the initial-state perturbation")
    parser.add_argument("--ipopt-every", type=int, default=1,
                        help="time the IPOPT path every N steps (0: never)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--write-docs", action="store_true",
                        help="update the MPC section of docs/benchmarks.md")
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.ipopt_every < 0 or not args.perturbation >= 0.0:
        parser.error("--repeats must be >= 1, --ipopt-every >= 0, --perturbation >= 0")
    command = "python scripts/bench_mpc.py " + " ".join(
        a for a in (argv if argv is not None else sys.argv[1:]) if a != "--write-docs")
    parts = []
    plants = ("linear", "fs") if args.plant == "both" else (args.plant,)
    for i, plant in enumerate(plants):
        res = run(plant, args.seed, args.perturbation, args.ipopt_every if i == 0 else 0,
                  args.repeats)
        parts.append(report(res, argparse.Namespace(**{**vars(args), "plant": plant}),
                            command.strip(), with_header=i == 0))
    text = "\n\n".join(parts)
    print(text)
    if args.write_docs:
        write_docs(text, REPO / "docs" / "benchmarks.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
