"""Benchmarks of the MPC's 10 ms step: the fast (DAQP) path against IPOPT, and the
offset-free correction on against off.

`time_mpc_steps` drives a start-up's worth of steps (150, over the run window)
in closed loop on the ZOH linear model of f_s or on f_s itself (integrated
with a stiff BDF solver between steps), from a perturbed initial state. Each
timed step is the whole `MPCController.step`: read the state, solve, return
the command. The IPOPT reference path is timed in the same run on the same
states (every `ipopt_every` steps, after the fast repeats). Figures: median,
99th percentile and maximum [ms], of the wall time and of the process's CPU
time (which time spent by other processes on a shared machine does not
inflate); the targets are median <= 0.5 ms, p99 <= 2 ms. `mpc_section`
renders them for the "MPC" section of docs/benchmarks.md, `write_mpc_section`
puts them there.

`offset_free_rows` times the configured MPC in the in-process closed loop at
the three operating points (the start towards the point's u_r), once as
configured and once with `offset_free` false, one BLAS thread.

`step_gap_rows` times the same closed loop with something between the controller's
steps: nothing but the loop's own ticks, a sleep or a busy spin as long as the rest of a
10 ms period, or a pass over a buffer larger than the caches. The SIL graph's
controller steps once per control period of wall time, after waiting for the plant
(docs/benchmarks.md: why its in-graph step time is not the in-process one).
"""


from __future__ import annotations

import os
import platform
import re
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lpre_controller.bench.campaign import reference_for
from lpre_controller.bench.closed_loop import run_closed_loop
from lpre_controller.bench.executors import single_thread_numerics
from lpre_controller.bench.operating_points import OPERATING_POINTS, RUN_END_S, RUN_START_S
from lpre_controller.mpc.robust_mpc import build_mpc
from lpre_controller.registry import build_controller, load_tuning
from lpre_controller.settings import MPCSettings, SolverPath
from lpre_controller.step_timing import StepTimer
from lpre_plant.model.nlss import build_fs
from lpre_plant.model.run_config import RunConfig

__all__ = [
    "PLANTS",
    "time_mpc_steps",
    "mpc_section",
    "mpc_benchmark",
    "write_mpc_section",
    "offset_free_step_times_ms",
    "offset_free_rows",
    "GAPS",
    "step_gap_times_ms",
    "step_gap_rows",
]

DT_S = 0.01
#: The plants between steps: the ZOH linear model of f_s, or f_s itself.
PLANTS = ("linear", "fs")


def _plant_step(kind: str, model: Any, lin: Any, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    if kind == "linear":
        return lin.x_r + lin.a_d @ (x - lin.x_r) + lin.b_d @ (u - lin.u_r)
    from scipy.integrate import solve_ivp

    sol = solve_ivp(lambda _t, xx: model.rhs(xx, u), (0.0, DT_S), x, method="BDF",
                    jac=lambda _t, xx: model.jacobians(xx, u)[0], rtol=1e-8, atol=1e-10)
    if not sol.success:
        raise RuntimeError(f"plant integration failed: {sol.message}")
    return sol.y[:, -1]


def time_mpc_steps(plant: str, seed: int, perturbation: float, ipopt_every: int,
                   repeats: int) -> dict[str, Any]:
    """Closed-loop runs of the fast path, then the IPOPT path on the first run's states.

    The IPOPT solves are timed after the fast repeats, on the recorded states,
    integral states and previous commands, so that neither path's timing is
    disturbed by the other's memory traffic.
    """
    model = build_fs()
    mpc = build_mpc(model, MPCSettings(solver=SolverPath.DAQP))
    assert mpc.problem is not None  # build_mpc resets at the nominal reference
    lin = mpc.problem.lin
    n_steps = round((RUN_END_S - RUN_START_S) / DT_S)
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
            t = RUN_START_S + k * DT_S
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


def mpc_section(res: dict[str, Any], plant: str, seed: int, perturbation: float,
                repeats: int, command: str, with_header: bool = True) -> str:
    """The markdown of one `time_mpc_steps` result (with the command and machine first)."""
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
        f"Run: {res['n_steps']} steps of 10 ms (t = {RUN_START_S} to {RUN_END_S} s) on the "
        f"{plant} plant from x_r (1 + {perturbation} U(-1, 1)) (seed {seed}), "
        f"{repeats} repeats; final max |x - x_r| = {res['final_error']:.2e}.",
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


def mpc_benchmark(plants: Sequence[str], seed: int, perturbation: float, ipopt_every: int,
                  repeats: int, command: str) -> str:
    """One run per plant (IPOPT timed on the first only), as the MPC section's text."""
    parts = []
    for i, plant in enumerate(plants):
        res = time_mpc_steps(plant, seed, perturbation, ipopt_every if i == 0 else 0, repeats)
        parts.append(mpc_section(res, plant, seed, perturbation, repeats, command,
                                 with_header=i == 0))
    return "\n\n".join(parts)


def write_mpc_section(text: str, path: Path) -> None:
    """Replace (or append) the '## MPC' section of `path` (docs/benchmarks.md); other
    sections stay."""
    section = f"## MPC\n\n{text}\n"
    old = path.read_text() if path.exists() else "# Benchmarks\n"
    pattern = re.compile(r"^## MPC\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(old):
        new = pattern.sub(lambda _m: section + "\n", old, count=1).rstrip("\n") + "\n"
    else:
        new = old.rstrip("\n") + "\n\n" + section
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(new)


def offset_free_step_times_ms(setpoint: Sequence[float], offset_free: bool,
                              repeat: int) -> np.ndarray:
    """The controller's own `solve_time_ms` of every step of `repeat` closed-loop runs at
    `setpoint`, with the tuning file's MPC and offset_free set as given."""
    x_r, u_r = reference_for(setpoint)
    values = dict(load_tuning("mpc"), offset_free=offset_free)
    times: list[float] = []
    for _ in range(repeat):
        run = run_closed_loop(build_controller("mpc", values), x_r, u_r,
                              RunConfig(start_sections=tuple(u_r)))
        times += [s.solve_time_ms for s in run.status]
    return np.array(times)


def offset_free_rows(repeat: int) -> Iterator[str]:
    """The offset-free on/off table (markdown), a line at a time as it is measured."""
    single_thread_numerics()
    yield "| point | offset-free | steps | median [ms] | p99 [ms] | max [ms] | on / off medians |"
    yield "|---|---|---|---|---|---|---|"
    for name, sp in OPERATING_POINTS.items():
        on, off = (offset_free_step_times_ms(sp, flag, repeat) for flag in (True, False))
        for flag, ts in (("on", on), ("off", off)):
            ratio = f"{np.median(on) / np.median(off):.2f}" if flag == "on" else ""
            yield (f"| {name} | {flag} | {ts.size} | {np.median(ts):.3f} | "
                   f"{np.percentile(ts, 99):.3f} | {ts.max():.3f} | {ratio} |")


#: What happens between two closed-loop steps in `step_gap_rows`.
GAPS = ("none", "sleep", "spin", "cache sweep")
#: The gap's length: a control period (10 ms) less the step and the loop's own ticks.
GAP_S = 0.009
#: The buffer swept by "cache sweep": larger than the last-level cache of the reference
#: machine's cores (lscpu), so the step finds none of its data there.
SWEEP_BYTES = 64 * 1024 * 1024


def _gap(kind: str, sweep: np.ndarray | None) -> Any:
    def before_step(_k: int, _t: float) -> None:
        if kind == "sleep":
            time.sleep(GAP_S)
        elif kind == "spin":
            end = time.perf_counter() + GAP_S
            while time.perf_counter() < end:
                pass
        elif kind == "cache sweep":
            assert sweep is not None
            sweep[::8] += 1.0  # one write per 64-byte line
    return None if kind == "none" else before_step


def step_gap_times_ms(kind: str, setpoint: Sequence[float] = OPERATING_POINTS["nominal"]
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(wall, CPU) [ms] of each closed-loop `MPCController.step` of one in-process run at
    `setpoint` with `kind` (GAPS) before each step: the controller's own
    `solve_time_ms`, and the thread's CPU time over the same call."""
    if kind not in GAPS:
        raise ValueError(f"gap must be one of {', '.join(GAPS)}, got {kind!r}")
    x_r, u_r = reference_for(setpoint)
    controller = build_controller("mpc", load_tuning("mpc"))
    sweep = np.zeros(SWEEP_BYTES // 8) if kind == "cache sweep" else None
    timed = controller.step = StepTimer(controller.step)
    run = run_closed_loop(controller, x_r, u_r, RunConfig(start_sections=tuple(u_r)),
                          before_step=_gap(kind, sweep))
    assert run.closed is not None  # run_closed_loop marks the closed-loop steps
    wall = np.array([s.solve_time_ms for s, closed in zip(run.status, run.closed,
                                                          strict=True) if closed])
    return wall, np.array(timed.cpu_ms)


def step_gap_rows(repeat: int) -> Iterator[str]:
    """The step-gap table (markdown): the gaps interleaved `repeat` times, one BLAS
    thread; median and p99 of the wall and CPU time per step over every repeat."""
    single_thread_numerics()
    walls: dict[str, list[np.ndarray]] = {k: [] for k in GAPS}
    cpus: dict[str, list[np.ndarray]] = {k: [] for k in GAPS}
    for _ in range(repeat):
        for kind in GAPS:
            wall, cpu = step_gap_times_ms(kind)
            walls[kind].append(wall)
            cpus[kind].append(cpu)
    base = float(np.median(np.concatenate(walls["none"])))
    yield ("| between steps | steps | wall median [ms] | wall p99 [ms] | CPU median [ms] "
           "| CPU p99 [ms] | wall median / none |")
    yield "|---|---|---|---|---|---|---|"
    for kind in GAPS:
        w, c = np.concatenate(walls[kind]), np.concatenate(cpus[kind])
        yield (f"| {kind} | {w.size} | {np.median(w):.3f} | {np.percentile(w, 99):.3f} | "
               f"{np.median(c):.3f} | {np.percentile(c, 99):.3f} | "
               f"{np.median(w) / base:.2f} |")
