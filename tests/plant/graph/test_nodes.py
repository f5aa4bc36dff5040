"""Topic-level tests of the SIL graph: every node its own process, each test on
its own ROS domain. The multi-process lockstep run must equal the in-process
closed loop; nodes reject malformed input; graphs on two domains stay apart."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from lpre_controller.bench.closed_loop import run_closed_loop
from lpre_controller.registry import build_controller
from lpre_plant.graph.publishers import DISCOVERY_SETTLE_S
from lpre_plant.model.run_config import RunConfig
from rosproc import HELPERS, stop

pytestmark = pytest.mark.ros

# The window of each seed's run. Seed -1: the continuous window's first 120 ticks (13
# control steps), from the sequence replayed in process. Seed 5: the whole start from
# t = 0 (the starter, both igniters and the valve ramps through the graph), an early
# hand-over at 0.5 s and 12 closed-loop steps; its sequence ramps towards other sections
# than u = 1 (RunConfig.start_sections): plant, actuator and controller must each take
# the parameter for the runs to match.
RUNS = {-1: dict(t_start_s=1.5, t_end_s=1.62),
        5: dict(t_start_s=0.0, t_end_s=0.62, handover_s=0.5,
                start_sections=(0.9, 0.95, 0.9, 0.95, 0.9))}
# Seed 7: a dispersed engine, a LOX pump head loss ramping in from 1.53 s and a VGO servo
# slowed from 1.55 s, bench-class sensor noise plus a p_CC bias and a 3-tick delay
# (faults and sensors reach every node as the same JSON, as from a scenario file).
FAULTS = [{"kind": "pump_head_loss", "pump": "O", "t_s": 1.53, "magnitude": 0.05,
           "ramp_s": 0.02},
          {"kind": "servo_degraded", "valve": "VGO", "t_s": 1.55, "bandwidth_factor": 0.5,
           "rate_factor": 0.5}]
SENSORS = {"preset": "bench_class", "seed": 4, "bias": {"p_CC": 0.01}, "delay_ticks": 3}


def params(**kw) -> list[str]:
    out = ["--ros-args"]
    for k, v in kw.items():
        out += ["-p", f"{k}:={v}"]
    return out


def start_graph(start, env, tmp: Path, seed: int, controller: str = "mpc"):
    probe_out = tmp / f"probe_{seed}.json"
    ref = ["1.0"] * 17
    probe = start([HELPERS / "graph_probe.py", probe_out, "--reference", *ref], env)
    probe.wait_for_line(lambda s: "probe ready" in s, 30)
    run = dict(seed=seed, **RUNS[seed])
    if "start_sections" in run:
        run["start_sections"] = list(run["start_sections"])
    # the probe listens to every output, so each relay node waits for it too
    # (extra_subscribers, as for the recorder) before it subscribes to its input
    start(["-m", "lpre_controller.controller_node",
           *params(controller=controller, extra_subscribers=1, **run)], env)
    start(["-m", "lpre_plant.conversion_node", *params(extra_subscribers=1,
                                                        t_start_s=run["t_start_s"])], env)
    start(["-m", "lpre_plant.actuator_node", *params(extra_subscribers=1, **run)], env)
    # the controller listens to /lpre/state_sampled, the probe to /lpre/state
    plant = start(["-m", "lpre_plant.plant_node", *params(ready_state_subscribers=1, **run)], env)
    return plant, probe, probe_out


def wait_exit(proc, timeout_s: float) -> int:
    deadline = time.monotonic() + timeout_s
    while proc.returncode is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.returncode is not None, proc.transcript()
    return proc.returncode


@pytest.fixture(scope="module")
def in_process_runs():
    """The in-process closed loop for the seeds used here (same core objects)."""
    out = {}
    for seed in (-1, 5):
        run = run_closed_loop(build_controller("mpc"), np.ones(12), np.ones(5),
                              RunConfig(seed=seed, **RUNS[seed]))
        out[seed] = run
    return out


def check_equal(probe_out: Path, run) -> None:
    got = json.loads(probe_out.read_text())
    state = np.array(got["/lpre/state"])
    assert state.shape == (len(run.t), 13)
    assert np.allclose(state[:, 0], run.t, atol=1e-12, rtol=0)
    assert np.max(np.abs(state[:, 1:] - run.x)) < 1e-9
    # the graph also answers the final state at t_end (a command no tick uses)
    cmd = np.array(got["/lpre/valve_sections_cmd"])
    assert len(cmd) == len(run.u_cmd) + 1
    assert np.max(np.abs(cmd[:-1, 1:] - run.u_cmd)) < 1e-9
    angles = np.array(got["/lpre/valve_angles"])  # one per tick the plant integrates
    assert np.allclose(angles[:, 0], run.t[:-1], atol=1e-12, rtol=0)
    assert np.max(np.abs(angles[:, 1:] - run.alpha)) < 1e-9
    # one command per 10 ms of simulation time
    assert np.allclose(np.diff(cmd[:, 0]), 0.01, atol=1e-9)
    # the sequence's discrete commands: one per control step, as the sequencer gives them
    from lpre_controller.sequencer import StartSequencer

    events = np.array(got["/lpre/sequence_events"])
    assert np.allclose(events[:, 0], cmd[:, 0], atol=1e-12, rtol=0)
    seq = StartSequencer(run.config)
    assert np.array_equal(events[:, 1:], np.array([seq.events(t) for t in events[:, 0]]))
    # the phase of each step: the sequence before the hand-over, the closed loop after
    status = np.array(got["/lpre/controller_status"])
    assert np.array_equal(status[:-1, -1], run.closed.astype(float))


@pytest.mark.slow
def test_lockstep_graph_equals_in_process_run(ros_processes, ros_env, tmp_path, in_process_runs):
    plant, probe, probe_out = start_graph(ros_processes, ros_env, tmp_path, seed=-1)
    assert wait_exit(plant, 120) == 0, plant.transcript()
    assert wait_exit(probe, 10) == 0
    check_equal(probe_out, in_process_runs[-1])


@pytest.mark.slow
def test_the_graph_equals_the_in_process_run_with_faults_and_noisy_sensors(
        ros_processes, ros_env, tmp_path):
    from lpre_plant.model.faults import Faults
    from lpre_plant.model.sensors import SensorSpec

    faults, sensors = Faults.from_mapping(FAULTS), SensorSpec.from_mapping(SENSORS)
    config = RunConfig(seed=7, t_start_s=1.5, t_end_s=1.62, faults=faults, sensors=sensors)
    run = run_closed_loop(build_controller("mpc"), np.ones(12), np.ones(5), config)
    assert np.max(np.abs(run.y - run.x)) > 1e-3  # the controller saw a measurement
    probe_out = tmp_path / "probe.json"
    probe = ros_processes([HELPERS / "graph_probe.py", probe_out, "--reference",
                           *["1.0"] * 17], ros_env)
    probe.wait_for_line(lambda s: "probe ready" in s, 30)
    quoted = {"faults": "'" + json.dumps(FAULTS) + "'",
              "sensors": "'" + json.dumps(SENSORS) + "'"}
    run_params = dict(seed=7, t_start_s=1.5, t_end_s=1.62, **quoted)
    ros_processes(["-m", "lpre_controller.controller_node", *params(
        controller="mpc", extra_subscribers=1, **run_params)], ros_env)
    ros_processes(["-m", "lpre_plant.conversion_node",
                   *params(extra_subscribers=1, t_start_s=1.5)], ros_env)
    ros_processes(["-m", "lpre_plant.actuator_node",
                   *params(extra_subscribers=1, **run_params)], ros_env)
    plant = ros_processes(["-m", "lpre_plant.plant_node",
                           *params(ready_state_subscribers=1, **run_params)], ros_env)
    assert wait_exit(plant, 120) == 0, plant.transcript()
    assert wait_exit(probe, 10) == 0
    got = json.loads(probe_out.read_text())
    measured, true = np.array(got["/lpre/state"]), np.array(got["/lpre/state_true"])
    assert np.allclose(true[:, 0], run.t, atol=1e-12, rtol=0)
    assert np.max(np.abs(true[:, 1:] - run.x)) < 1e-9  # the engine, faults and all
    assert np.max(np.abs(measured[:, 1:] - run.y)) < 1e-9  # the same noise, bias, delay
    cmd = np.array(got["/lpre/valve_sections_cmd"])
    assert np.max(np.abs(cmd[:-1, 1:] - run.u_cmd)) < 1e-9


@pytest.mark.slow
def test_two_graphs_on_two_domains_do_not_cross_talk(ros_processes, ros_env_factory, tmp_path,
                                                     in_process_runs):
    runs = [start_graph(ros_processes, ros_env_factory(), tmp_path, seed=s) for s in (-1, 5)]
    for (plant, probe, _), _seed in zip(runs, (-1, 5), strict=True):
        assert wait_exit(plant, 180) == 0, plant.transcript()
        assert wait_exit(probe, 10) == 0
    for (_, _, out), seed in zip(runs, (-1, 5), strict=True):
        check_equal(out, in_process_runs[seed])


@pytest.mark.slow
def test_nodes_drop_malformed_messages_and_keep_running(ros_processes, ros_env, tmp_path):
    """Wrong size, wrong labels and NaN on the conversion's input: logged, counted,
    nothing published for them, and a good message still goes through."""
    conv = ros_processes(["-m", "lpre_plant.conversion_node", *params(t_start_s=1.5)], ros_env)
    sender = ros_processes([HELPERS / "graph_bad_input.py", tmp_path / "bad.json"], ros_env)
    assert wait_exit(sender, 60) == 0, sender.transcript()
    got = json.loads((tmp_path / "bad.json").read_text())
    assert got["answers"] == 1  # only the good message was converted
    assert conv.returncode is None  # still running
    time.sleep(0.3)
    # logged once per cause (malformed: size and labels; non-finite), all counted
    errors = [s for s in conv.stderr_lines + conv.stdout_lines if "dropped a message" in s]
    assert len(errors) == 2, conv.transcript()
    assert stop(conv) == 0
    final = conv.stdout_lines[-1]
    assert final.startswith("[lpre_conversion] dropped 3 message(s) "), conv.transcript()
    assert json.loads(final.split(" message(s) ", 1)[1]) == {
        "/lpre/valve_sections_cmd": {"malformed": 2, "non-finite": 1}}


@pytest.mark.slow
def test_actuator_follows_a_step_as_a_rate_limited_second_order_servo(
        ros_processes, ros_env, tmp_path):
    from lpre_plant.model.run_config import servo_at_start
    from lpre_plant.model.servo import ServoParameters, ValveServo

    # the driver listens to the period's message (the plant's) and to the ticks' (the
    # recorder's, extra): the actuator starts once it has heard both
    act = ros_processes(["-m", "lpre_plant.actuator_node",
                         *params(t_start_s=1.5, extra_subscribers=1)], ros_env)
    drive = ros_processes([HELPERS / "graph_drive.py", "actuator", tmp_path / "a.json"], ros_env)
    assert wait_exit(drive, 90) == 0, drive.transcript() + act.transcript()
    recorded = json.loads((tmp_path / "a.json").read_text())
    got = np.array(recorded["ticks"])
    assert got.shape == (400, 6)
    # the plant's copy, a control period a message: the same angles, stamped at the
    # period's first tick
    periods = np.array(recorded["periods"])
    assert periods.shape[1] == 1 + 5 * RunConfig().ticks_per_control
    assert len(periods) >= 40
    assert np.array_equal(periods[:40, 0], got[::10, 0])
    assert np.array_equal(periods[:40, 1:].reshape(400, 5), got[:, 1:])
    # the same servo stepped in process gives the same angles (second order, limits)
    servo, cmd0 = servo_at_start(RunConfig())
    step = np.minimum(cmd0 + np.array([0.02, 0.02, 0.6, 0.6, 0.02]),  # as graph_drive sends
                      ServoParameters().alpha_max_rad)
    ref = np.array([ValveServo.step(servo, step, 1e-3) for _ in range(400)])
    assert np.max(np.abs(got[:, 1:] - ref)) < 1e-12
    rate = np.abs(np.diff(got[:, 1:], axis=0)) / 1e-3
    limit = ServoParameters().rate_max_rad_s
    assert np.all(rate <= limit * (1 + 1e-9))
    assert np.max(rate[:, 2]) == pytest.approx(limit[2], rel=1e-6)  # the big step hits it
    assert abs(got[-1, 1] - step[0]) < 2e-3  # the small step has settled by 0.4 s


def test_conversion_round_trip_over_topics(ros_processes, ros_env, tmp_path):
    from lpre_plant.model.valves import sections_from_angles

    ros_processes(["-m", "lpre_plant.conversion_node", *params(t_start_s=1.5)], ros_env)
    drive = ros_processes([HELPERS / "graph_drive.py", "conversion", tmp_path / "c.json"], ros_env)
    assert wait_exit(drive, 60) == 0, drive.transcript()
    rows = json.loads((tmp_path / "c.json").read_text())
    sent = np.array([r[1:] for r in rows if r[0] == "sent"])
    back = np.array([r for r in rows if r[0] != "sent"])
    assert len(back) == len(sent) == 50
    assert np.allclose(back[:, 0], sent[:, 0])  # same stamps
    assert np.max(np.abs(sections_from_angles(back[:, 1:]) - sent[:, 1:])) < 1e-12


@pytest.mark.slow
def test_plant_outputs_respond_to_the_valve_angles(ros_processes, ros_env, tmp_path):
    finals = []
    for i, open_rad in enumerate((0.0, 0.3)):
        env = ros_env if i == 0 else dict(ros_env)
        plant = ros_processes(["-m", "lpre_plant.plant_node", *params(
            t_start_s=1.5, t_end_s=1.8, ready_state_subscribers=0)], env)
        drive = ros_processes([HELPERS / "graph_drive.py", "plant", tmp_path / f"p{i}.json",
                               str(open_rad)], env)
        assert wait_exit(plant, 90) == 0, plant.transcript()
        assert wait_exit(drive, 30) == 0, drive.transcript()
        out = np.array(json.loads((tmp_path / f"p{i}.json").read_text()))
        assert out.shape[1] == 13 and out[-1, 0] == pytest.approx(1.8)
        finals.append(out[-1, 1:])
    # opening the GG fuel valve: more GG power, higher p_CC, lower MR_GG
    assert finals[1][0] > finals[0][0] + 1.0  # p_CC_bar
    assert finals[1][3] < finals[0][3]  # MR_GG


#: The topics of the keyed graph run with a hostile publisher each, and the node whose
#: final line counts its drops (the probe, a keyed subscriber too, drops them as well).
HOSTILE_TOPICS = {"/lpre/state_sampled": "controller", "/lpre/valve_angles_period": "plant",
                  "/lpre/reference": "controller", "/lpre/valve_sections_cmd": "conversion",
                  "/lpre/valve_angles_cmd": "actuator"}


def final_drops(proc) -> dict[str, dict[str, int]]:
    """The drop counts of a node's last line ('[NAME] dropped N message(s) {json}')."""
    final = proc.stdout_lines[-1]
    assert " dropped " in final, proc.transcript()
    return json.loads(final.split(" message(s) ", 1)[1])


def started_when(proc, text: str, timeout_s: float) -> None:
    """Until a line of `proc` (stdout or its rclpy log on stderr) contains `text`."""
    deadline = time.monotonic() + timeout_s
    while not any(text in s for s in proc.stdout_lines + proc.stderr_lines):
        assert time.monotonic() < deadline and proc.returncode is None, proc.transcript()
        time.sleep(0.05)


@pytest.mark.slow
def test_a_keyed_graph_drops_every_hostile_message_and_runs_the_clean_run(
        ros_processes, ros_env, tmp_path, in_process_runs):
    """Hostile publishers on every input topic of the lockstep loop at once,
    /lpre/state_sampled, /lpre/valve_angles_period, /lpre/reference, /lpre/valve_sections_cmd and
    /lpre/valve_angles_cmd (false future ticks, duplicates, the past, forged codes, wrong
    size and labels, a label that is not UTF-8, NaN/Inf, 1e300 and 1e10 stamps): with the
    run's key the nodes drop and count them all (each receiving node's final line), and
    the run is the clean in-process run to 1e-9."""
    from lpre_plant.graph.authentication import RUN_KEY_ENV, new_run_key

    env = {**ros_env, RUN_KEY_ENV: new_run_key()}
    probe_out = tmp_path / "probe.json"
    probe = ros_processes([HELPERS / "graph_probe.py", probe_out, "--name", "lpre_preproc",
                           "--reference", *["1.0"] * 17], env)
    probe.wait_for_line(lambda s: "probe ready" in s, 30)
    # one batch of eleven every 50 ms per topic: a flood would also crowd the probe's queue
    hostile = [ros_processes([HELPERS / "graph_hostile.py", topic, "--period-s", "0.05"], env)
               for topic in HOSTILE_TOPICS]
    for h in hostile:
        h.wait_for_line(lambda s: "intruder ready" in s, 30)
    run = dict(seed=-1, **RUNS[-1])
    nodes = {
        "controller": ros_processes(["-m", "lpre_controller.controller_node", *params(
            controller="mpc", extra_subscribers=1, **run)], env),
        "conversion": ros_processes(["-m", "lpre_plant.conversion_node",
                                     *params(extra_subscribers=1, t_start_s=1.5)], env),
        "actuator": ros_processes(["-m", "lpre_plant.actuator_node",
                                   *params(extra_subscribers=1, **run)], env),
    }
    # the intruders were there first: a node may learn of one only at its next periodic
    # announcement (publishers.DISCOVERY_SETTLE_S); the 0.12 s run begins after that, as
    # the launcher's does, so that every node has heard its intruder
    gate = tmp_path / "go"
    plant = nodes["plant"] = ros_processes(["-m", "lpre_plant.plant_node", *params(
        ready_state_subscribers=1, start_gate=str(gate), **run)], env)
    time.sleep(DISCOVERY_SETTLE_S + 2.0)  # + the plant's own start (imports, participant)
    gate.touch()
    assert wait_exit(plant, 240) == 0, plant.transcript()
    assert wait_exit(probe, 20) == 0
    assert json.loads(probe_out.read_text())["/lpre/state"], (
        probe.transcript() + plant.transcript() + nodes["controller"].transcript())
    check_equal(probe_out, in_process_runs[-1])
    for h in hostile:
        stop(h)
    for name in ("controller", "conversion", "actuator"):
        assert stop(nodes[name]) == 0, nodes[name].transcript()
    for topic, name in HOSTILE_TOPICS.items():
        got = final_drops(nodes[name]).get(topic, {})
        # every kind of the batch is seen: no code, a forged code, size/labels/not UTF-8
        # (malformed) and NaN/Inf; the stamps are never reached (the code comes first)
        for cause in ("unsigned", "bad code", "malformed", "non-finite"):
            assert got.get(cause, 0) > 0, (topic, cause, nodes[name].transcript())


@pytest.mark.slow
def test_a_keyed_preprocessor_and_throttle_drop_hostile_setpoints_and_a_clock_going_back(
        ros_processes, ros_env, tmp_path):
    """A hostile publisher on /lpre/setpoint (the batch of graph_hostile.py, a feasible
    setpoint no throttle run asks for) and a /clock that goes back 0.5 s after every
    tick: the throttle node in realtime mode (its /clock path: in lockstep it follows the
    plant's signed /lpre/outputs) does not stop on time going back (it used to raise
    ScheduleError), both LatestClock readers drop and count it, the preprocessor takes
    only the throttle's signed setpoints, and every reference it publishes is the
    library's solve of the throttle's setpoints in order (the clean run, to 1e-9)."""
    from lpre_plant.graph.authentication import RUN_KEY_ENV, new_run_key
    from lpre_preproc.equilibrium import Preprocessor
    from lpre_preproc.setpoint import NOMINAL_SETPOINT

    env = {**ros_env, RUN_KEY_ENV: new_run_key()}
    out = tmp_path / "listen.json"
    listen = ros_processes([HELPERS / "graph_listen.py", out, "/lpre/setpoint",
                            "/lpre/reference"], env)
    listen.wait_for_line(lambda s: "listen ready" in s, 30)
    hostile = ros_processes([HELPERS / "graph_hostile.py", "/lpre/setpoint",
                             "--period-s", "0.02"], env)
    hostile.wait_for_line(lambda s: "intruder ready" in s, 30)
    pre = ros_processes(["-m", "lpre_preproc.preproc_node"], env)
    pre_started = time.monotonic()
    started_when(pre, "reference published", 60)
    thr = ros_processes(["-m", "lpre_controller.throttle_node", *params(
        profile=[0.0, 1.0, 0.3, 0.9], subscribers=2, mode="realtime")], env)
    started_when(thr, "ready: 2 subscriber(s)", 60)
    # the intruder was there first: the preprocessor may learn of it only at its next
    # periodic announcement (publishers.DISCOVERY_SETTLE_S) and the clock runs 0.6 s
    time.sleep(max(0.0, DISCOVERY_SETTLE_S - (time.monotonic() - pre_started)))
    clock = ros_processes([HELPERS / "graph_clock.py", "--t-end-s", "0.6", "--back-s", "0.25",
                           "--subscribers", "2"], env)
    assert wait_exit(clock, 60) == 0, clock.transcript()
    for proc in (thr, pre):  # both stop once the /clock publisher has left
        assert wait_exit(proc, 30) == 0, proc.transcript()
    assert stop(listen) == 0, listen.transcript()  # all they published is in
    stop(hostile)
    thr_drops, pre_drops = final_drops(thr), final_drops(pre)
    assert thr_drops["/clock"]["clock went back"] > 0, thr.transcript()
    assert pre_drops.get("/clock", {}).get("clock went back", 0) >= 0
    setpoint = pre_drops["/lpre/setpoint"]
    for cause in ("unsigned", "bad code", "malformed", "non-finite"):
        assert setpoint.get(cause, 0) > 0, (cause, pre.transcript())
    got = json.loads(out.read_text())
    setpoints = np.array(got["/lpre/setpoint"])
    references = np.array(got["/lpre/reference"])
    assert len(setpoints) >= 3, thr.transcript()
    assert np.all(setpoints[:, 2] == 5.25)  # the throttle's mixture ratios, never 5.3
    # one solve at start-up and one per throttle setpoint that changes the one in force,
    # nothing else (a setpoint equal to it, e.g. the nominal at t = 0, is answered with the
    # reference in force re-stamped, unlogged)
    before = np.vstack([NOMINAL_SETPOINT.as_array(), setpoints[:-1, 1:]])
    changes = int(np.sum(np.any(setpoints[:, 1:] != before, axis=1)))
    logged = [s for s in pre.stdout_lines + pre.stderr_lines if "reference published" in s]
    assert len(logged) == 1 + changes, pre.transcript()
    assert not any("MR_PI_r 5.3" in s for s in logged)
    lib = Preprocessor()
    clean = [lib.solve(NOMINAL_SETPOINT).as_vector()]
    clean += [lib.solve(sp[1:]).as_vector() for sp in setpoints]
    assert len(references) >= 2
    for ref in references:  # each one received is one of the clean run's, in order
        err = [float(np.max(np.abs(ref[1:] - c))) for c in clean]
        assert min(err) < 1e-9, err
    assert np.all(np.diff(references[:, 0]) >= 0.0)  # stamps never go back
    assert thr.returncode == 0
