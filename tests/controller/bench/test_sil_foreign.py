"""End to end: a foreign publisher on /lpre/state_sampled (the controller's input: a
keyless peer sending well-formed false states for future ticks, and malformed ones)
fails a lockstep `sil.py` run, naming it; with --allow-foreign-publishers the run is
the clean run (same KPIs), its kpis.json counting what the nodes dropped. The clean
run's status names the reference in force.

The intruder is on the domain before the launch. With Fast DDS's default announcement
period (3 s) the nodes may learn of it only 3 s after they start, and a run of 1.5 s
lasts 0.5 s of wall at three times real time: in one CI run the run ended before the
controller had heard the intruder (nothing misreported: the KPIs were the clean run's, but
no drop to count). So this intruder announces itself every 0.25 s, as the run's nodes do
(sil_graph.NODE_DISCOVERY_PROFILE), and every node hears it within a fraction of a second
of its start, seconds before the plant's first tick: the drops no longer depend on how
fast the graph runs. The launcher's watch with a peer on the default period is tested in
tests/plant/graph/test_node_parameters.py."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rosproc import HELPERS, stop

pytestmark = [pytest.mark.ros, pytest.mark.e2e, pytest.mark.slow]

ROOT = HELPERS.parent.parent


def _sil(env: dict[str, str], out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "sil.py"), "--controller",
                           "lqr", "--from", "1.5", "--t-end", "3.0", "--timeout", "60",
                           "--out", str(out), *extra], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def _kpi_values(out: Path) -> dict:
    doc = json.loads((out / "kpis.json").read_text())
    return {k: v for k, v in doc.items() if k not in ("source", "dropped_messages")}


def test_a_foreign_publisher_fails_the_run_unless_allowed(ros_env, ros_processes, tmp_path):
    from lpre_controller.bench.sil_graph import FASTDDS_PROFILES_ENV, NODE_DISCOVERY_PROFILE

    profile = tmp_path / "intruder.xml"
    profile.write_text(NODE_DISCOVERY_PROFILE)
    intruder = ros_processes([HELPERS / "graph_hostile.py", "/lpre/state_sampled", "--period-s",
                              "0.05"], {**ros_env, FASTDDS_PROFILES_ENV: str(profile)})
    intruder.wait_for_line(lambda line: "intruder ready" in line, 30)

    refused = _sil(ros_env, tmp_path / "refused")
    assert refused.returncode == 1, refused.stdout + refused.stderr
    assert "foreign publisher: /intruder publishes /lpre/state_sampled" in refused.stderr
    assert "the run failed: foreign publisher(s) on the graph's input topics" in refused.stderr
    assert "Traceback" not in refused.stdout + refused.stderr
    assert not (tmp_path / "refused" / "kpis.json").exists()

    allowed = _sil(ros_env, tmp_path / "allowed", "--allow-foreign-publishers")
    assert allowed.returncode == 0, allowed.stdout + allowed.stderr
    assert "foreign publisher: /intruder publishes /lpre/state_sampled" in allowed.stderr
    assert "the nodes dropped" in allowed.stdout
    doc = json.loads((tmp_path / "allowed" / "kpis.json").read_text())
    state_drops = doc["dropped_messages"]["lpre_controller"]["/lpre/state_sampled"]
    assert state_drops.get("unsigned", 0) > 0 and state_drops.get("bad code", 0) > 0
    # the recording holds the foreign messages; the report skipped them by their codes
    skipped = doc["source"]["skipped_messages"]["/lpre/state_sampled"]
    assert skipped.get("unsigned", 0) > 0 and skipped.get("bad code", 0) > 0
    stop(intruder)  # gone (by PID) before the clean run

    clean = _sil(ros_env, tmp_path / "clean")
    assert clean.returncode == 0, clean.stdout + clean.stderr
    assert json.loads((tmp_path / "clean" / "kpis.json").read_text())["dropped_messages"] == {}
    assert _kpi_values(tmp_path / "allowed") == _kpi_values(tmp_path / "clean")

    from lpre_plant.recording.reader import read_vectors

    series = read_vectors(tmp_path / "clean" / "run.mcap")
    status, reference = series["/lpre/controller_status"], series["/lpre/reference"]
    assert len(reference) == 1 and len(status) == 151  # 1.5 .. 3 s every 10 ms
    np.testing.assert_array_equal(status.column("reference_t"), reference.t[0])
