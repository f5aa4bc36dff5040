"""End to end: scripts/run_sil.sh and scripts/sil.py run the whole graph, record
it, report it; same seed, same recording; a killed node stops the graph."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rosproc import HELPERS

pytestmark = [pytest.mark.ros, pytest.mark.e2e]

ROOT = HELPERS.parent.parent


def test_run_sil_nominal_mpc_writes_recording_kpis_and_plots(ros_env, tmp_path):
    out = tmp_path / "run"
    res = subprocess.run(["bash", str(ROOT / "scripts" / "run_sil.sh"), "--controller", "mpc",
                          "--out", str(out)], env=ros_env, cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    kpis = json.loads((out / "kpis.json").read_text())
    for key in ("settling_time_s", "overshoot_pct", "constraints_verified_s", "static_error_pct"):
        assert key in kpis
    assert set(kpis["static_error_pct"]) >= {"p_CC", "MR_CC", "MR_GG", "MR_PI"}
    assert list(out.glob("*.png"))
    from rosbags.highlevel import AnyReader

    with AnyReader([out / "run.mcap"]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    # nothing lost: every message the graph published in the run is in the file
    assert counts["/lpre/state"] == 1501  # every tick from 1.5 s to 3 s
    assert counts["/clock"] == 1501
    assert counts["/lpre/valve_angles"] == 1500  # one per integrated tick
    for topic in ("/lpre/valve_sections_cmd", "/lpre/valve_angles_cmd",
                  "/lpre/controller_status", "/lpre/outputs"):
        assert counts[topic] == 151, topic  # every 10 ms, t_end included
    assert counts["/lpre/reference"] == 1


def test_sil_refuses_an_infeasible_setpoint_before_starting_any_node(ros_env, tmp_path):
    """The start towards the setpoint needs its u_r: a setpoint the preprocessor
    refuses ends the launcher at once with the reason, and no node is started."""
    out = tmp_path / "bad"
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "sil.py"), "--setpoint", "1.3",
                          "5.25", "6", "1", "--out", str(out)], env=ros_env, cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stdout + res.stderr
    assert "refused" in res.stderr and "A_VGH" in res.stderr
    assert not (out / "pids.json").exists()
    assert not list((out / "logs").glob("*.log"))


def test_nominal_start_option_reaches_the_nodes(ros_env, tmp_path):
    """--start nominal at the minimum point: the run starts from the nominal start
    (p_CC 1.049 at 1.5 s), not from the start towards 0.7 (0.805)."""
    from lpre_plant.recording.reader import read_vectors

    p0 = {}
    for start in ("reference", "nominal"):
        proc = _sil(ros_env, tmp_path / start, -1, "--point", "minimum", "--start", start,
                    "--t-end", "1.52")
        text, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, text
        state = read_vectors(tmp_path / start / "run.mcap")["/lpre/state"]
        p0[start] = float(state.data[0, 2])
    assert p0["reference"] == pytest.approx(0.805, abs=0.002)
    assert p0["nominal"] == pytest.approx(1.049, abs=0.002)


def _sil(env, out: Path, seed: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(ROOT / "scripts" / "sil.py"), "--controller",
                             "lqr", "--seed", str(seed), "--out", str(out), "--no-report",
                             *extra], env=env, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def test_same_seed_gives_the_same_recording(ros_env, tmp_path):
    from lpre_plant.recording.reader import read_vectors

    series = []
    for i in range(2):
        proc = _sil(ros_env, tmp_path / f"r{i}", seed=11)
        out, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, out
        series.append(read_vectors(tmp_path / f"r{i}" / "run.mcap"))
    a, b = series
    for topic in ("/lpre/state", "/lpre/valve_sections_cmd", "/lpre/valve_angles",
                  "/lpre/outputs"):
        assert np.array_equal(a[topic].t, b[topic].t), topic
        assert np.array_equal(a[topic].data, b[topic].data), topic


def test_killing_a_node_stops_the_graph_and_keeps_the_recording(ros_env, tmp_path):
    out = tmp_path / "killed"
    proc = _sil(ros_env, out, seed=3)
    plant_log = out / "logs" / "plant.log"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if plant_log.exists() and "ready:" in plant_log.read_text():
            break
        time.sleep(0.05)
    else:
        proc.kill()
        pytest.fail("the graph never got ready")
    time.sleep(0.3)  # mid-run
    pids = json.loads((out / "pids.json").read_text())
    t_kill = time.monotonic()
    os.kill(pids["controller"], signal.SIGKILL)
    text, _ = proc.communicate(timeout=30)
    stopped_after = time.monotonic() - t_kill
    assert proc.returncode == 1, text
    assert "controller exited with code -9" in text
    assert stopped_after < 2.0 + 1.0  # 2 s to stop, plus the launcher's own exit
    for name, pid in pids.items():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)  # every node is gone
        assert name
    from lpre_plant.recording.reader import read_vectors

    rec = read_vectors(out / "run.mcap")
    assert len(rec["/lpre/state"].t) > 10


def test_controller_replayed_from_a_recording_repeats_its_commands(ros_env, tmp_path):
    """Replay-in-the-loop: the controller node alone, fed the recorded reference and
    states by the player, publishes the recorded commands."""
    from lpre_plant.recording.reader import read_vectors

    rec_dir = tmp_path / "rec"
    proc = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "sil.py"), "--controller",
                             "mpc", "--seed", "2", "--out", str(rec_dir), "--no-report"],
                            env=ros_env, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    text, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, text
    bag = rec_dir / "run.mcap"
    recorded = read_vectors(bag)["/lpre/valve_sections_cmd"]

    def py(*args, **kw):
        return subprocess.Popen([sys.executable, *map(str, args)], env=ros_env, cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                **kw)

    ctrl = py("-m", "lpre_controller.controller_node", "--ros-args", "-p", "controller:=mpc",
              "-p", "seed:=2")
    probe_out = tmp_path / "probe.json"
    probe = py(HELPERS / "graph_probe.py", probe_out, "--seconds", "60",
               "--stop-after-commands", str(len(recorded.t)))
    try:
        ref = py(ROOT / "scripts" / "replay.py", bag, "--topics", "/lpre/reference",
                 "--wait-for-subscribers", "1", "--wait-timeout-s", "30", "--linger-s", "2")
        assert ref.wait(60) == 0, ref.stdout.read()
        play = py(ROOT / "scripts" / "replay.py", bag, "--topics", "/lpre/state",
                  "--wait-for-subscribers", "2", "--wait-timeout-s", "30", "--rate", "0.5",
                  "--start-delay-s", "0.5")
        assert play.wait(60) == 0, play.stdout.read()
        probe.wait(60)
    finally:
        for p in (ctrl, probe):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                p.wait(10)
    got = np.array(json.loads(probe_out.read_text())["/lpre/valve_sections_cmd"])
    assert len(got) == len(recorded.t)
    assert np.array_equal(got[:, 0], recorded.t)
    assert np.max(np.abs(got[:, 1:] - recorded.data)) < 1e-12


def test_realtime_run_is_paced_by_the_wall_clock_and_counts_deadline_misses(ros_env, tmp_path):
    from lpre_plant.recording.reader import read_vectors

    out = tmp_path / "rt"
    proc = _sil(ros_env, out, -1, "--realtime", "--t-end", "2.0")
    text, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, text
    log = (out / "logs" / "plant.log").read_text()
    wall = float(log.split("simulated in ")[1].split(" s wall")[0])
    # 0.5 s simulated at a real-time factor of 1: never faster (a loaded machine is later)
    assert 0.49 <= wall < 10.0
    ctl = (out / "logs" / "controller.log").read_text()
    steps, misses_logged = (int(v) for v in re.search(
        r"stopping after (\d+) steps: (\d+) deadline miss", ctl).groups())
    status = read_vectors(out / "run.mcap")["/lpre/controller_status"]
    # 51 control instants in 1.5 s to 2.0 s: each one is a step or a counted miss
    # (a slow step is both); a loaded machine misses some, never most
    assert len(status.t) == steps >= 10
    misses = status.data[:, list(status.names).index("deadline_miss")]
    assert np.all(np.diff(misses) >= 0)  # a running count
    assert misses[-1] <= misses_logged
    assert steps + misses_logged >= 45, ctl


def test_throttle_profile_through_the_graph(ros_env, tmp_path):
    """sil.py --throttle: the throttle node plays the default profile on
    /lpre/setpoint, rate-limited; the preprocessor answers every setpoint with a
    reference; the MPC follows: every limit holds from 1.9 s, the plateaus at 0.7
    and back at 1.0 end within 0.1 % in p_CC, the 1.2 plateau (A_VGH at full
    opening) within 1.5 %."""
    from lpre_plant.recording.reader import read_vectors

    out = tmp_path / "thr"
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "sil.py"), "--controller", "mpc",
                          "--throttle", "--out", str(out)], env=ros_env, cwd=ROOT,
                         capture_output=True, text=True, timeout=400)
    assert res.returncode == 0, res.stdout + res.stderr
    v = read_vectors(out / "run.mcap")
    sp, ref, st = v["/lpre/setpoint"], v["/lpre/reference"], v["/lpre/state"]
    assert sp.t[0] == pytest.approx(3.0, abs=0.02)  # nothing before the profile starts
    assert len(ref.t) == len(sp.t) + 1  # the initial reference, then one per setpoint
    rate = np.abs(np.diff(sp.data[:, 0])) / np.maximum(np.diff(sp.t), 1e-9)
    assert np.all(rate <= 0.5 * 1.05 + 1e-6)  # the limiter, up to clock sampling
    assert set(np.round(sp.data[:, 0], 6)) >= {0.7, 1.2, 1.0}
    assert np.allclose(sp.data[:, 1:], [5.25, 6.0, 1.0])
    kpis = json.loads((out / "kpis.json").read_text())
    assert kpis["constraints_verified_s"] is not None and kpis["constraints_verified_s"] <= 1.9
    for t0, t1, p, tol in ((5.1, 5.2, 0.7, 1e-3), (7.1, 7.2, 1.2, 1.5e-2), (8.5, 8.6, 1.0, 1e-3)):
        m = (st.t >= t0) & (st.t <= t1)
        assert abs(st.data[m, 2].mean() - p) / p < tol, (p, st.data[m, 2].mean())


@pytest.mark.parametrize(("param", "message"), [
    ("profile:=[3.0]", "profile must be pairs"),
    ("mixture_ratios:=[5.25, 6.0]", "mixture_ratios must be 3 positive numbers"),
])
def test_throttle_node_refuses_bad_parameters(ros_env, param, message):
    res = subprocess.run([sys.executable, "-m", "lpre_controller.throttle_node", "--ros-args",
                          "-p", param], env=ros_env, cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2, res.stdout + res.stderr
    assert message in res.stderr
