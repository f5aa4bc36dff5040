"""lpre_controller.step_timing: each step call's wall and CPU time, the final line and
its reading back."""

from __future__ import annotations

import time

import pytest

from lpre_controller.step_timing import StepTimer, parse_step_line, step_time_line


def test_a_timer_keeps_each_calls_wall_and_cpu_time_and_passes_the_result_through():
    def busy(x, t):
        end = time.thread_time() + 0.002  # 2 ms of this thread's CPU
        while time.thread_time() < end:
            pass
        return x + t

    def idle(x, t):
        time.sleep(0.005)  # wall time, no CPU to speak of
        return x - t

    timer, sleeper = StepTimer(busy), StepTimer(idle)
    assert timer(1.0, 2.0) == 3.0 and sleeper(1.0, 2.0) == -1.0
    assert timer.cpu_ms[0] >= 2.0 and timer.wall_ms[0] >= timer.cpu_ms[0] * 0.9
    assert sleeper.wall_ms[0] >= 5.0 and sleeper.cpu_ms[0] < 2.0


def test_a_call_that_raises_is_not_kept():
    def failing(x, t):
        raise RuntimeError("no solution")

    timer = StepTimer(failing)
    with pytest.raises(RuntimeError, match="no solution"):
        timer(0.0, 0.0)
    assert timer.wall_ms == [] and timer.cpu_ms == []


def test_the_final_line_reads_back():
    timer = StepTimer(lambda x, t: x)
    for _ in range(5):
        timer(0.0, 0.0)
    got = parse_step_line("other lines\n" + step_time_line(timer.wall_ms, timer.cpu_ms))
    assert set(got) == {"node_step_wall_median_ms", "node_step_wall_p99_ms",
                        "step_cpu_median_ms", "step_cpu_p99_ms"}
    assert all(v >= 0.0 for v in got.values())
    assert parse_step_line(step_time_line([], [])) == {}
