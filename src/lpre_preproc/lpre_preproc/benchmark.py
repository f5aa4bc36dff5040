"""Benchmark of the preprocessor: solve time per setpoint, cold and warm, over a grid.

Cold: a preprocessor in cold mode (continuation from nominal every time).
Warm: one preprocessor that solves the grid in order, each point continued
from the nearest point solved before. `time_preprocessor` also times refusals
and the start-up (building the CasADi functions and solving nominal); each
figure is the median over `repeat` runs per setpoint; the grid is the
supported envelope of docs/preprocessor.md. `solve_time_section` renders the
"Preprocessor" section of docs/benchmarks.md and `write_section` puts it
there; `envelope_table` scans the feasible MR_PI windows.
"""

from __future__ import annotations

import os
import platform
import re
import statistics
import time
from collections.abc import Callable
from datetime import date
from functools import partial
from importlib import metadata
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from lpre_preproc.equilibrium import Preprocessor, PreprocSettings, StartMode
from lpre_preproc.errors import SetpointError
from lpre_preproc.flows import gg_flow_share, mr_pi_for_gg_share
from lpre_preproc.setpoint import NOMINAL_SETPOINT

__all__ = [
    "SECTION_TITLE",
    "REFUSED",
    "with_share",
    "grid",
    "time_preprocessor",
    "solve_time_section",
    "write_section",
    "mr_pi_window",
    "envelope_table",
]

_N = NOMINAL_SETPOINT
NOMINAL_SHARE = gg_flow_share(_N.mr_pi_r, _N.mr_cc_r, _N.mr_gg_r)
SECTION_TITLE = "## Preprocessor"
#: Setpoints the preprocessor refuses, one per reason.
REFUSED = [
    (1.3, 5.25, 6.0, 1.0),  # a valve beyond full opening
    (1.0, 5.0, 6.0, 1.0),  # over-speed at the equilibrium
    (1.0, 5.6, 6.0, 1.0),  # GG share too small: no equilibrium
]

T = TypeVar("T")


def with_share(p_cc: float, mr_cc: float, mr_gg: float, q: float) -> tuple[float, ...]:
    """The setpoint at (p_CC, MR_CC, MR_GG) whose GG flow share is q times nominal."""
    return (p_cc, mr_pi_for_gg_share(q * NOMINAL_SHARE, mr_cc, mr_gg), mr_cc, mr_gg)


def grid() -> list[tuple[float, ...]]:
    """The supported envelope (the points of tests/preproc/test_equilibrium.py but nominal
    itself, which every preprocessor has solved at construction)."""
    points: list[tuple[float, ...]] = [(p, _N.mr_pi_r, _N.mr_cc_r, _N.mr_gg_r)
                                       for p in (0.7, 0.8, 0.9, 1.1, 1.2)]
    for p in (0.7, 0.85, 1.0):
        for cc in (5.5, 6.0, 6.5):
            for gg in (0.85, 1.0, 1.15):
                for q in (1.0, 1.05, 1.1):
                    points.append(with_share(p, cc, gg, q))
    for p in (1.1, 1.2):
        for cc in (6.0, 6.5):
            for q in (0.97, 0.99):
                points.append(with_share(p, cc, 1.0, q))
    return points


def timed(fn: Callable[[], T]) -> tuple[float, T]:
    """(wall time [s], result) of fn()."""
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def time_preprocessor(repeat: int) -> dict[str, Any]:
    """Start-up, cold and warm solve times over `grid()`, refusals and a cache hit [s],
    with the Newton iterations and continuation steps of each point."""
    points = grid()
    build = []
    for _ in range(repeat):
        dt, _pre = timed(Preprocessor)
        build.append(dt)
    cold_pre = Preprocessor(settings=PreprocSettings(start=StartMode.COLD))
    cold_t, cold_it, cold_steps = [], [], []
    for sp in points:
        times = []
        for _ in range(repeat):
            cold_pre.clear_cache()
            dt, ref = timed(partial(cold_pre.equilibrium, sp))
            times.append(dt)
        cold_t.append(statistics.median(times))
        cold_it.append(ref.iterations)
        cold_steps.append(ref.continuation_steps)
    warm_runs = []
    warm_it: list[int] = []
    warm_steps: list[int] = []
    for _ in range(repeat):
        pre = Preprocessor()
        run = []
        warm_it, warm_steps = [], []
        for sp in points:
            dt, ref = timed(partial(pre.equilibrium, sp))
            run.append(dt)
            warm_it.append(ref.iterations)
            warm_steps.append(ref.continuation_steps)
        warm_runs.append(run)
    warm_t = [statistics.median(col) for col in zip(*warm_runs, strict=True)]
    refused = []
    for sp in REFUSED:
        times, reason = [], ""
        for _ in range(repeat):
            pre = Preprocessor()
            t0 = time.perf_counter()
            try:
                pre.equilibrium(sp)
            except SetpointError as err:
                reason = str(err)
            times.append(time.perf_counter() - t0)
        refused.append((sp, statistics.median(times), reason))
    hit_pre = Preprocessor()
    hit_pre.equilibrium(points[1])
    hit, _ = timed(lambda: hit_pre.equilibrium(points[1]))
    return {
        "n": len(points), "build": statistics.median(build), "cold": cold_t, "warm": warm_t,
        "cold_it": cold_it, "warm_it": warm_it, "cold_steps": cold_steps,
        "warm_steps": warm_steps, "refused": refused, "hit": hit,
    }


def _ms(v: float) -> str:
    return f"{1e3 * v:.1f}"


def solve_time_section(res: dict[str, Any], command: str, repeat: int) -> str:
    """The Preprocessor section of docs/benchmarks.md (markdown) for `time_preprocessor`'s
    result, made by `command`."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [
        SECTION_TITLE,
        "",
        f"Command: `{command}` ({date.today().isoformat()}, {os.cpu_count()} cores, load "
        f"{load:.1f}, Python {platform.python_version()}, CasADi {metadata.version('casadi')}).",
        "",
        f"Solve time of `Preprocessor.equilibrium` per setpoint over the {res['n']} points of "
        "the supported envelope (docs/preprocessor.md), median of "
        f"{repeat} runs per point; wall time including the limit checks.",
        "Cold: continuation from nominal every time. Warm: the grid solved in order by one "
        "preprocessor, each point continued from the nearest point solved before.",
        "",
        "| start | median [ms] | p90 [ms] | max [ms] | Newton iterations (median / max) | "
        "continuation steps (median / max) |",
        "|---|---|---|---|---|---|",
    ]
    for name, key in (("cold", "cold"), ("warm", "warm")):
        t = np.array(res[key])
        it = np.array(res[f"{key}_it"])
        st = np.array(res[f"{key}_steps"])
        lines.append(
            f"| {name} | {_ms(np.median(t))} | {_ms(np.percentile(t, 90))} | {_ms(t.max())} | "
            f"{int(np.median(it))} / {it.max()} | {int(np.median(st))} / {st.max()} |"
        )
    lines += [
        "",
        "Start-up in a process that has imported the packages (CasADi functions with exact "
        f"Hessians, nominal solve): {_ms(res['build'])} ms. "
        f"A setpoint solved before is recalled from the cache in {1e3 * res['hit']:.3f} ms.",
        "",
        "Refusals (a fresh preprocessor each time, so continuation from nominal):",
        "",
        "| setpoint | time [ms] | reason starts with |",
        "|---|---|---|",
    ]
    for sp, t, reason in res["refused"]:
        short = re.sub(r"\s+", " ", reason)[:90]
        lines.append(f"| {list(sp)} | {_ms(t)} | {short}... |")
    lines += [
        "",
        "The machine is shared with other work, so single timings are noisy; the medians are "
        "what to compare.",
        "",
    ]
    return "\n".join(lines)


def write_section(path: Path, section: str) -> None:
    """Replace (or append) the Preprocessor section of `path`; other sections stay."""
    text = path.read_text() if path.exists() else "# Benchmarks\n\n"
    pattern = re.compile(rf"^{re.escape(SECTION_TITLE)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(text):
        text = pattern.sub(lambda _m: section, text, count=1)
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.write_text(text.rstrip("\n") + "\n")


def mr_pi_window(pre: Preprocessor, p_cc: float, mr_cc: float, mr_gg: float,
                 tol: float) -> tuple[float, float, float, float] | None:
    """The feasible MR_PI interval at (p_CC, MR_CC, MR_GG), by a scan of the GG share and
    bisection of its ends: (share low, share high, MR_PI at the high share, MR_PI at the
    low one); None when no share in 0.7..1.4 x nominal is feasible."""

    def ok(q: float) -> bool:
        try:
            pre.equilibrium(with_share(p_cc, mr_cc, mr_gg, q))
        except SetpointError:
            return False
        return True

    qs = np.arange(0.70, 1.401, 0.02)
    good = [q for q in qs if ok(q)]
    if not good:
        return None

    def edge(inside: float, outside: float) -> float:
        while abs(outside - inside) > tol:
            mid = 0.5 * (inside + outside)
            inside, outside = (mid, outside) if ok(mid) else (inside, mid)
        return inside

    lo = edge(good[0], good[0] - 0.02) if good[0] > qs[0] else good[0]
    hi = edge(good[-1], good[-1] + 0.02) if good[-1] < qs[-1] else good[-1]
    pi_at = [with_share(p_cc, mr_cc, mr_gg, q)[1] for q in (hi, lo)]
    return lo, hi, pi_at[0], pi_at[1]


def envelope_table() -> str:
    """The feasible GG share and MR_PI window at each (p_CC, MR_CC, MR_GG) (markdown)."""
    pre = Preprocessor()
    rows = [
        "| p_CC_r | MR_CC_r | MR_GG_r | GG share / nominal | MR_PI_r window |",
        "|---|---|---|---|---|",
    ]
    for p in (0.7, 0.85, 1.0, 1.1, 1.2):
        for cc in (5.5, 6.0, 6.5):
            for gg in (0.85, 1.0, 1.15):
                w = mr_pi_window(pre, p, cc, gg, 1e-3)
                if w is None:
                    rows.append(f"| {p} | {cc} | {gg} | none | none |")
                else:
                    lo, hi, pi_lo, pi_hi = w
                    rows.append(f"| {p} | {cc} | {gg} | {lo:.3f}..{hi:.3f} | "
                                f"{pi_lo:.3f}..{pi_hi:.3f} |")
    return "\n".join(rows)
