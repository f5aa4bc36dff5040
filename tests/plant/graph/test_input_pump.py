"""lpre_plant.graph.input_pump: the pumped subscriptions lose nothing and keep their
order, subscriptions created later are picked up, the executor's timers still
run, a spin told `until` stops once it holds, and LatestClock gives the newest /clock
on demand."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rosproc import HELPERS

pytestmark = pytest.mark.ros

PEER = HELPERS / "pump_peer.py"


def test_pump_takes_every_message_in_order_and_serves_timers(ros_env):
    n = 500
    result = subprocess.run([sys.executable, str(PEER), str(n)], env=ros_env,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    seen = json.loads(result.stdout.strip().splitlines()[-1])
    assert seen["got"] == [float(k) for k in range(n)]
    # the pump takes them in bulk; the executor, served every 10 ms, may take a few
    assert 0.9 * n <= seen["handled"] <= n
    # a 10 ms timer over 0.3 s of idle pumping: 12 to 15 calls on the quiet
    # 2-core machine (each wait may run to its 50 ms timeout before the executor
    # is served); 4 still says "served", not starved, on a loaded one
    assert seen["timer_calls"] >= 4
    assert seen["before_clock"] is None
    assert seen["clock"] == pytest.approx(3.5)
    # spin_once(until=...) stops after the message that makes it true; nothing is lost
    assert seen["until_first"] == seen["until_got"] == 3
    assert seen["burst"] == [float(k) for k in range(n, n + 10)]
