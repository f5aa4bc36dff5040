"""Timing a controller's step calls: wall and this thread's CPU time of each call
(`StepTimer`), the controller node's final line on them (`step_time_line`) and that line
read back (`parse_step_line`, scripts/bench_sil.py).

The CPU time (time.thread_time) set against the wall time tells a step that did more work
from one that was not running; both cover the same span, the whole step call. No rclpy.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["STEP_LINE", "StepTimer", "parse_step_line", "step_time_line"]

#: The final line `step_time_line` writes, as `parse_step_line` reads it.
STEP_LINE = re.compile(r"closed-loop steps: \d+, wall median ([\d.]+) p99 ([\d.]+) ms, "
                       r"CPU median ([\d.]+) p99 ([\d.]+) ms")


class StepTimer:
    """A step callable (a controller's ``step(x, t)``) that also keeps each call's wall
    and thread CPU time [ms] (`wall_ms`, `cpu_ms`); a call that raises is not kept."""

    def __init__(self, step: Callable[..., Any]) -> None:
        self.step = step
        self.wall_ms: list[float] = []
        self.cpu_ms: list[float] = []

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        c0, w0 = time.thread_time(), time.perf_counter()
        out = self.step(*args, **kwargs)
        self.cpu_ms.append(1e3 * (time.thread_time() - c0))
        self.wall_ms.append(1e3 * (time.perf_counter() - w0))
        return out



def step_time_line(wall_ms: list[float], cpu_ms: list[float]) -> str:
    """The controller node's final line on its closed-loop steps: wall and CPU time of the
    whole step call, median and 99th percentile [ms] (`STEP_LINE`)."""
    if not wall_ms:
        return "[lpre_controller] closed-loop steps: none"
    w, c = np.asarray(wall_ms), np.asarray(cpu_ms)
    return (f"[lpre_controller] closed-loop steps: {w.size}, wall median {np.median(w):.3f} "
            f"p99 {np.percentile(w, 99):.3f} ms, CPU median {np.median(c):.3f} "
            f"p99 {np.percentile(c, 99):.3f} ms")


def parse_step_line(text: str) -> dict[str, float]:
    """The median and p99 of the steps' wall and CPU time [ms] from a `step_time_line` in
    `text` (a node's log), keyed ``node_step_wall_median_ms``, ``node_step_wall_p99_ms``,
    ``step_cpu_median_ms``, ``step_cpu_p99_ms``; empty without one."""
    m = STEP_LINE.search(text)
    if m is None:
        return {}
    keys = ("node_step_wall_median_ms", "node_step_wall_p99_ms", "step_cpu_median_ms",
            "step_cpu_p99_ms")
    return dict(zip(keys, (float(v) for v in m.groups()), strict=True))
