"""scripts/bench_discovery.py end to end on one small round: every probe sees the
publisher that was there first, and the table has its two rows of five figures."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from lpre_plant.graph.discovery_benchmark import measure

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SCRIPT = Path(__file__).resolve().parents[3] / "scripts" / "bench_discovery.py"


def test_every_probe_sees_the_publisher_and_gets_its_messages():
    results = measure([sys.executable, str(SCRIPT)], k=2, rounds=1)
    assert len(results) == 2
    for r in results:
        assert r["seen_s"] is not None and 0.0 <= r["seen_s"] < 15.0
        assert r["message_s"] is not None and 0.0 <= r["message_s"] < 15.0


def test_the_script_prints_the_table():
    import subprocess

    out = subprocess.run([sys.executable, str(SCRIPT), "-k", "1", "--rounds", "1"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert lines[0].startswith("| 1 probes, 1 at a time") and len(lines) == 4
    for line in lines[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert len(cells) == 6 and cells[-1] == "0"
        assert all(re.fullmatch(r"\d+\.\d\d", c) for c in cells[1:5])
        assert float(cells[1]) <= float(cells[2]) <= float(cells[4])
