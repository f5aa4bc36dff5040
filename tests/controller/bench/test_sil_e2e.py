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
    # nothing lost: every message the graph published in the run is in the file, from
    # the start command on (the whole start-up through the graph)
    assert counts["/lpre/state"] == 3001  # every tick from 0 s to 3 s
    assert counts["/lpre/valve_angles"] == 3000  # one per integrated tick
    # the plant's copy of them, a period a message, is not recorded (the same values)
    assert "/lpre/valve_angles_period" not in counts
    # the controller's input and the lockstep /clock: each control instant, t_end included
    for topic in ("/lpre/valve_sections_cmd", "/lpre/valve_angles_cmd",
                  "/lpre/controller_status", "/lpre/outputs", "/lpre/sequence_events",
                  "/lpre/state_sampled", "/clock"):
        assert counts[topic] == 301, topic  # every 10 ms, t_end included
    assert counts["/lpre/reference"] == 1
    assert "/lpre/state_true" not in counts  # ideal sensors: /lpre/state is the truth


def test_the_whole_start_up_equals_the_in_process_run_and_the_window_alone(ros_env, tmp_path):
    """The default graph run (0 to 3 s: the sequencer's ramps and ignitions through the
    conversion and the actuator, the hand-over at 1.5 s, the closed loop) equals the
    in-process runner from t = 0 to 1e-9; a run of the window alone (--from 1.5, from the
    sequence replayed in process) gives the same states from 1.5 s and the same KPIs."""
    from lpre_controller.bench.closed_loop import run_closed_loop
    from lpre_controller.bench.sil_graph import start_sections
    from lpre_controller.registry import build_controller
    from lpre_plant.model.run_config import RunConfig
    from lpre_plant.recording.reader import read_vectors
    from lpre_preproc.equilibrium import build_preprocessor

    kpis, rec = {}, {}
    for name, extra in (("whole", []), ("window", ["--from", "1.5"])):
        proc = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "sil.py"),
                                 "--controller", "mpc", "--out", str(tmp_path / name), *extra],
                                env=ros_env, cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        text, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, text
        kpis[name] = json.loads((tmp_path / name / "kpis.json").read_text())
        rec[name] = read_vectors(tmp_path / name / "run.mcap")
    ref = build_preprocessor().solve((1.0, 5.25, 6.0, 1.0))
    run = run_closed_loop(build_controller("mpc"), ref.x_r, ref.u_r, RunConfig(
        t_start_s=0.0, start_sections=tuple(start_sections((1.0, 5.25, 6.0, 1.0)))))
    state = rec["whole"]["/lpre/state"]
    assert np.allclose(state.t, run.t, atol=1e-12, rtol=0)
    assert np.max(np.abs(state.data - run.x)) < 1e-9
    cmd = rec["whole"]["/lpre/valve_sections_cmd"]
    assert np.max(np.abs(cmd.data[:-1] - run.u_cmd)) < 1e-9
    # the sequence's ignitions, commanded through the graph, and the hand-over at 1.5 s
    events = rec["whole"]["/lpre/sequence_events"]
    first_on = [float(events.t[np.argmax(events.data[:, i] > 0.5)]) for i in range(3)]
    assert first_on == pytest.approx([0.05, 0.28, 0.45], abs=1e-9)
    status = rec["whole"]["/lpre/controller_status"]
    phase = status.data[:, list(status.names).index("phase")]
    assert float(status.t[np.argmax(phase > 0.5)]) == pytest.approx(1.5, abs=1e-9)
    assert np.all(phase[status.t < 1.5 - 1e-9] == 0.0) and np.all(phase[status.t > 1.5] == 1.0)
    # the window alone: the same states from 1.5 s, the same KPIs
    window = rec["window"]["/lpre/state"]
    tail = state.t >= 1.5 - 1e-9
    assert np.max(np.abs(window.data - state.data[tail])) < 1e-9
    for key in ("settling_time_s", "overshoot_pct", "constraints_verified_s", "iae_p_cc_s"):
        if kpis["whole"].get(key) is not None:
            assert kpis["window"][key] == pytest.approx(kpis["whole"][key], abs=1e-6), key
    for key, value in kpis["whole"]["static_error_pct"].items():
        assert kpis["window"]["static_error_pct"][key] == pytest.approx(value, abs=1e-6), key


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
                    "--from", "1.5", "--t-end", "1.52")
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
    """Determinism from t = 0: two runs of a dispersed engine, the same decoded values."""
    from lpre_plant.recording.reader import read_vectors

    series = []
    for i in range(2):
        proc = _sil(ros_env, tmp_path / f"r{i}", seed=11)
        out, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, out
        series.append(read_vectors(tmp_path / f"r{i}" / "run.mcap"))
    a, b = series
    for topic in ("/lpre/state", "/lpre/valve_sections_cmd", "/lpre/valve_angles",
                  "/lpre/outputs", "/lpre/sequence_events", "/lpre/valve_angles_cmd"):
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
    sampled states (/lpre/state_sampled) by the player, publishes the recorded commands."""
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
        # the controller's input: the recorded states of the control instants
        play = py(ROOT / "scripts" / "replay.py", bag, "--topics", "/lpre/state_sampled",
                  "--wait-for-subscribers", "1", "--wait-timeout-s", "30", "--rate", "0.5",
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
    proc = _sil(ros_env, out, -1, "--realtime", "--from", "1.5", "--t-end", "2.0")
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
    /lpre/setpoint at every control instant (lockstep), rate-limited; the preprocessor
    answers every setpoint with a reference of the same stamp; the MPC follows: every
    limit holds from 1.9 s, and the report scores each plateau: 0.7 and back at 1.0
    within 0.1 % in p_CC, the 1.2 plateau (A_VGH at full opening) within 1.5 %."""
    from lpre_plant.recording.reader import read_vectors

    out = tmp_path / "thr"
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "sil.py"), "--controller", "mpc",
                          "--throttle", "--from", "1.5", "--out", str(out)], env=ros_env,
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    v = read_vectors(out / "run.mcap")
    sp, ref = v["/lpre/setpoint"], v["/lpre/reference"]
    assert np.allclose(np.diff(sp.t), 0.01, atol=1e-9)  # one at every control instant
    assert np.array_equal(ref.t[-len(sp.t):], sp.t)  # each answered at its own stamp
    moved = np.flatnonzero(np.diff(sp.data[:, 0]) != 0.0) + 1
    rate = np.abs(np.diff(sp.data[moved, 0])) / np.diff(sp.t[moved])
    assert np.all(rate <= 0.5 + 1e-6)  # the limiter, on simulation time
    assert set(np.round(sp.data[:, 0], 6)) >= {0.7, 1.2, 1.0}
    assert np.allclose(sp.data[:, 1:], [5.25, 6.0, 1.0])
    kpis = json.loads((out / "kpis.json").read_text())
    assert kpis["constraints_verified_s"] is not None and kpis["constraints_verified_s"] <= 1.9
    plateaus = {round(p["setpoint"]["p_CC_r"], 6): p for p in kpis["plateaus"]}
    assert set(plateaus) == {0.7, 1.0, 1.2}, kpis["plateaus"]
    for p_cc, tol in ((0.7, 0.1), (1.2, 1.5)):
        assert abs(plateaus[p_cc]["static_error_pct"]["p_CC"]) < tol, plateaus[p_cc]


def test_a_throttle_run_is_bit_reproducible(ros_env, tmp_path):
    """Two lockstep runs of a throttle scenario (the setpoint steps while the loop runs)
    give identical decoded messages on every topic; only the controller's solve time, a
    wall-clock measurement, may differ."""
    from lpre_plant.recording.reader import read_vectors

    scenario = tmp_path / "step.yaml"
    scenario.write_text("description: a throttle step for the reproducibility test\n"
                        "throttle: {points: [[1.5, 1.0], [2.0, 1.0], [2.0, 0.9]], "
                        "rate_max_per_s: 0.5}\nt_end_s: 2.6\n")
    recs = []
    for i in range(2):
        proc = _sil(ros_env, tmp_path / f"r{i}", 5, "--scenario", str(scenario))
        text, _ = proc.communicate(timeout=400)
        assert proc.returncode == 0, text
        recs.append(read_vectors(tmp_path / f"r{i}" / "run.mcap"))
    a, b = recs
    assert set(a) == set(b) and "/lpre/setpoint" in a
    assert len(set(np.round(a["/lpre/setpoint"].data[:, 0], 6))) > 5  # it did move
    for topic in a:
        da, db = a[topic].data, b[topic].data
        if topic == "/lpre/controller_status":
            keep = [i for i, n in enumerate(a[topic].names) if n != "solve_time_ms"]
            da, db = da[:, keep], db[:, keep]
        assert np.array_equal(a[topic].t, b[topic].t), topic
        assert np.array_equal(da, db), topic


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


def test_a_faulted_scenario_run_marks_its_faults_in_the_report(ros_env, tmp_path):
    """A scenario with a fault: the launcher records the run's faults (DIR/faults.json)
    and the report marks their onsets (kpis.json "events", the plots' lines)."""
    scenario = tmp_path / "fault.yaml"
    scenario.write_text("description: a LOX pump head loss for the report test\n"
                        "point: nominal\nt_end_s: 1.8\n"
                        "faults: [{kind: pump_head_loss, pump: O, t_s: 1.6, magnitude: 0.05}]\n")
    out = tmp_path / "run"
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "sil.py"), "--controller", "lqr",
                          "--scenario", str(scenario), "--from", "1.5", "--out", str(out)],
                         env=ros_env, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    assert json.loads((out / "faults.json").read_text())[0]["kind"] == "pump_head_loss"
    events = json.loads((out / "kpis.json").read_text())["events"]
    assert any(abs(e["t_s"] - 1.6) < 1e-9 and "pump_head_loss O" in e["label"]
               for e in events), events
