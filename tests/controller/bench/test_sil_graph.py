"""The SIL launcher's pieces that need no ROS: setpoint choice, the nodes' shared
parameters, the package's parameter file, starting, watching and stopping
processes by PID (plain Python processes stand in for the nodes), the checks made
before anything starts, the output-folder rules and the scripts' option types."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lpre_controller.bench.graph_processes import (
    GraphProcesses,
    LogWaitTimeout,
    RunStopped,
    StopSignals,
    signal_exit_code,
)
from lpre_controller.bench.operating_points import NOMINAL_SETPOINT, THROTTLE_END_S
from lpre_controller.bench.sil_graph import (
    EXIT_REFUSED,
    SilRun,
    run_parameters,
    run_setpoint,
    run_sil,
    sil_params_file,
)
from lpre_plant.cli.arg_types import (
    ArgumentParser,
    finite_float,
    float_above,
    int64,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
    ros_domain_id,
    ros_params_file,
)
from lpre_plant.cli.output_folder import check_output_folder, prepare_run_folder
from lpre_plant.errors import OutputFolderError
from lpre_preproc.errors import SetpointError


@pytest.mark.parametrize(
    ("point", "setpoint", "expected"),
    [
        (None, None, NOMINAL_SETPOINT),
        ("minimum", None, (0.7, 5.25, 6.0, 1.0)),
        ("maximum", None, (1.2, 5.25, 6.0, 1.0)),
        (None, [0.9, 5.2, 6.1, 1.05], (0.9, 5.2, 6.1, 1.05)),
    ],
    ids=["default-nominal", "minimum", "maximum", "explicit"],
)
def test_run_setpoint_is_the_explicit_one_else_the_named_point(point, setpoint, expected):
    assert run_setpoint(point, setpoint) == expected


@pytest.mark.parametrize(
    ("point", "setpoint", "match"),
    [
        ("peak", None, "unknown operating point 'peak'; known: nominal, minimum, maximum"),
        (None, [1.0, 5.25, 6.0], "a setpoint has 4 numbers"),
    ],
    ids=["unknown-point", "three-numbers"],
)
def test_run_setpoint_refuses_bad_input(point, setpoint, match):
    with pytest.raises(ValueError, match=match):
        run_setpoint(point, setpoint)


def _run(tmp_path: Path, **kw) -> SilRun:
    return SilRun(controller="mpc", setpoint=NOMINAL_SETPOINT, out=tmp_path, **kw)


def test_run_parameters_of_the_default_run(tmp_path):
    from lpre_plant.model.sensors import SensorSpec

    params = run_parameters(_run(tmp_path))

    assert params["seed"] == -1 and params["mode"] == "lockstep"
    assert params["extra_subscribers"] == 1  # the recorder
    assert len(params["start_sections"]) == 5
    assert all(isinstance(v, float) for v in params["start_sections"])
    assert "t_end_s" not in params
    # the whole start-up from the start command, the hand-over at 1.5 s
    assert params["t_start_s"] == 0.0 and params["handover_s"] == 1.5
    assert json.loads(params["faults"]) == []
    assert SensorSpec.from_mapping(json.loads(params["sensors"])).is_ideal


def test_a_scenario_gives_the_run_its_faults_sensors_and_hand_over(tmp_path):
    from lpre_controller.bench.scenario import load_scenario
    from lpre_controller.bench.sil_graph import scenario_sil_run
    from lpre_plant.model.faults import Faults
    from lpre_plant.model.sensors import SensorSpec

    scenario = load_scenario("dispersed_fault_noisy")
    run = scenario_sil_run(scenario, controller="lqr", out=tmp_path, seed=None)
    params = run_parameters(run)

    assert run.seed == scenario.seed == 7 and params["seed"] == 7
    assert Faults.from_mapping(json.loads(params["faults"])) == scenario.faults
    assert SensorSpec.from_mapping(json.loads(params["sensors"])) == scenario.sensors
    assert not scenario.sensors.is_ideal and scenario.faults.faults
    assert scenario_sil_run(scenario, controller="lqr", out=tmp_path, seed=3).seed == 3
    throttled = scenario_sil_run(load_scenario("throttle_up_1_2"), controller="mpc",
                                 out=tmp_path)
    assert throttled.throttle and throttled.throttle_profile is not None


@pytest.mark.parametrize(
    ("options", "words"),
    [
        ({"handover_s": 0.3}, "not after the start sequence's last command"),
        ({"handover_s": 3.2}, "must be before the run's end"),
        ({"handover_s": float("nan")}, "handover_s must be a finite number"),
        ({"handover_s": 1.234}, "not on the control grid"),
        ({"t_start_s": 1.6}, "after handover_s = 1.5 s"),
    ],
    ids=["before-the-last-ignition", "after-the-end", "nan", "off-grid", "window-after"],
)
def test_a_bad_hand_over_is_refused_with_its_reason_before_any_node_starts(
        tmp_path, repo_root, capsys, options, words):
    run = _run(tmp_path / "out", **options)

    assert run_sil(run, repo_root) == EXIT_REFUSED
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sil: run refused: ") and words in err[0], err
    assert not (tmp_path / "out").exists()  # nothing on disk touched


@pytest.mark.parametrize(
    ("options", "expected"),
    [
        ({"start": "nominal"}, {"start_sections": None}),
        ({"record": False}, {"extra_subscribers": 0}),
        ({"realtime": True, "seed": 7}, {"mode": "realtime", "seed": 7}),
        ({"throttle": True}, {"t_end_s": THROTTLE_END_S}),
        ({"throttle": True, "t_end_s": 2.0}, {"t_end_s": 2.0}),
    ],
    ids=["nominal-start", "no-record", "realtime-seed", "throttle", "t-end-over-throttle"],
)
def test_run_parameters_follow_the_options(tmp_path, options, expected):
    params = run_parameters(_run(tmp_path, **options))

    for key, value in expected.items():
        assert params.get(key) == value, key


def test_a_refused_setpoint_is_refused_before_any_node_starts(tmp_path):
    run = SilRun(controller="mpc", setpoint=(1.3, 5.25, 6.0, 1.0), out=tmp_path)

    with pytest.raises(SetpointError, match="A_VGH"):
        run_parameters(run)


def test_the_node_parameter_file_is_the_package_data():
    path = sil_params_file()

    assert path.is_file() and path.name == "sil.yaml"
    assert path.parent.parent.name == "lpre_plant"


ECHO_ARGS = "import json, sys; print(json.dumps(sys.argv[1:]), flush=True)"


def _graph(tmp_path: Path) -> GraphProcesses:
    return GraphProcesses(dict(os.environ), tmp_path / "logs", tmp_path)


def test_processes_get_their_parameters_and_log_to_their_file(tmp_path):
    graph = _graph(tmp_path)
    graph.start("echo", ["-c", ECHO_ARGS], {"setpoint": [1.0, 5.25], "seed": 3},
                params_file=tmp_path / "p.yaml")
    graph.wait_for_log("echo", "]", timeout_s=30.0)
    graph.procs["echo"].wait(30)

    args = json.loads((tmp_path / "logs" / "echo.log").read_text())
    assert args == ["--ros-args", "--params-file", str(tmp_path / "p.yaml"),
                    "-p", "setpoint:=[1.0, 5.25]", "-p", "seed:=3"]
    assert graph.first_failure() is None


def test_a_failed_process_is_reported_and_the_rest_are_stopped_by_pid(tmp_path):
    graph = _graph(tmp_path)
    graph.start("sleeper", ["-c", "import time; print('ready:', flush=True); time.sleep(60)"],
                {})
    graph.start("failing", ["-c", "raise SystemExit(3)"], {})
    graph.wait_for_log("sleeper", "ready:", timeout_s=30.0)
    with pytest.raises(RuntimeError, match="failing exited with code 3 before the run started; "
                       "see .*failing.log"):
        graph.wait_for_log("failing", "never", timeout_s=30.0)

    assert graph.first_failure() == ("failing", 3)
    report = graph.stop_all(grace_s=2.0)
    assert all(p.poll() is not None for p in graph.procs.values())
    assert graph.procs["sleeper"].returncode != 0  # ended by the signal
    assert report.forced == {} and report.seconds < 2.0  # SIGINT was enough


@pytest.mark.slow
def test_a_node_hanging_after_its_final_line_is_killed_after_the_teardown_time(tmp_path):
    """A node that has printed its final line and then hangs (in the middleware's teardown,
    seen once in CI) is killed TEARDOWN_S later, not after the whole SIGINT grace; one that
    has not said its last line yet gets the grace."""
    from lpre_controller.bench.graph_processes import TEARDOWN_S

    hang = ("import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
            "signal.signal(signal.SIGTERM, signal.SIG_IGN); print('ready:', flush=True); ")
    graph = _graph(tmp_path)
    graph.start("done", ["-c", hang + "print('[lpre_x] dropped 0 message(s) {}', flush=True); "
                         "time.sleep(60)"], {})
    graph.wait_for_log("done", "dropped 0", timeout_s=30.0)
    assert graph.said_last_line("done")
    t0 = time.monotonic()
    report = graph.stop_all(grace_s=10.0)
    took = time.monotonic() - t0
    assert graph.procs["done"].returncode == -signal.SIGKILL
    assert TEARDOWN_S <= took < TEARDOWN_S + 1.0
    # the launcher's line says how long the stop took and which node had to be killed
    assert report.seconds == pytest.approx(took, abs=0.05)
    assert report.forced == {"done": f"SIGKILL {TEARDOWN_S:g} s after its final line"}
    assert report.describe().startswith("every node stopped in ")
    assert report.describe().endswith(f"(done: SIGKILL {TEARDOWN_S:g} s after its final line)")

    graph = _graph(tmp_path / "second")
    graph.start("busy", ["-c", hang + "time.sleep(60)"], {})
    graph.wait_for_log("busy", "ready:", timeout_s=30.0)
    assert not graph.said_last_line("busy")
    t0 = time.monotonic()
    report = graph.stop_all(grace_s=2.0)
    assert time.monotonic() - t0 >= 2.0 + 2.0  # SIGINT's grace, then SIGTERM's, then KILL
    assert graph.procs["busy"].returncode == -signal.SIGKILL
    assert report.forced == {"busy": "SIGKILL"}  # the last signal it needed


def test_a_stop_that_leaves_a_process_running_says_so():
    from lpre_controller.bench.graph_processes import StopReport

    assert StopReport(0.5, {}).describe() == "every node stopped in 0.50 s"
    assert StopReport(9.1, {"plant": "SIGKILL"}, ("plant",)).describe() == (
        "stopping took 9.10 s and left plant running after SIGKILL (plant: SIGKILL)")


def test_a_process_that_ends_with_code_0_is_seen_as_ended(tmp_path):
    graph = _graph(tmp_path)
    graph.start("quits", ["-c", "pass"], {})
    graph.procs["quits"].wait(30)

    assert graph.first_failure() is None  # exit 0 is no "failure" of its own ...
    assert graph.ended() == ("quits", 0)  # ... but the launcher sees that it ended
    assert graph.ended(exclude=("quits",)) is None


def test_a_log_wait_runs_out_of_time_naming_the_log(tmp_path):
    graph = _graph(tmp_path)
    graph.start("sleeper", ["-c", "import time; time.sleep(60)"], {})
    with pytest.raises(LogWaitTimeout, match="sleeper did not log 'ready' within 0.3 s"):
        graph.wait_for_log("sleeper", "ready", timeout_s=0.3)
    graph.stop_all(grace_s=2.0)


def test_pids_are_written_at_every_start_and_groups_are_stopped(tmp_path):
    pids_file = tmp_path / "pids.json"
    graph = GraphProcesses(dict(os.environ), tmp_path / "logs", tmp_path, pids_file)
    # a node with a child of its own: stopping the node's group stops the child too
    graph.start("parent", ["-c", "import subprocess, sys, time; "
                           "c = subprocess.Popen([sys.executable, '-c', 'import time; "
                           "time.sleep(60)']); print(c.pid, flush=True); time.sleep(60)"], {})
    assert json.loads(pids_file.read_text()) == {"parent": graph.procs["parent"].pid}
    graph.start("other", ["-c", "import time; time.sleep(60)"], {})
    assert set(json.loads(pids_file.read_text())) == {"parent", "other"}
    graph.wait_for_log("parent", "\n", timeout_s=30.0)
    child = int((tmp_path / "logs" / "parent.log").read_text())

    graph.stop_all(grace_s=2.0)
    assert all(p.poll() is not None for p in graph.procs.values())
    deadline = time.monotonic() + 10
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(child)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (not yet reaped by init) is gone too
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP],
                         ids=["SIGINT", "SIGTERM", "SIGHUP"])
def test_stop_signals_become_a_flag_and_an_exit_code(sig):
    with StopSignals() as signals:
        signals.check()  # nothing yet
        os.kill(os.getpid(), sig)
        with pytest.raises(RunStopped) as stop:
            signals.check()
        os.kill(os.getpid(), signal.SIGINT)  # a second signal changes nothing
        assert signals.received == sig
    assert signal_exit_code(stop.value.signum) == {signal.SIGINT: 130, signal.SIGTERM: 143,
                                                   signal.SIGHUP: 129}[sig]
    assert signal.getsignal(sig) is not signals._on_signal  # handlers put back


# --- before anything starts: nothing on disk touched ---------------------------------


def test_a_refused_setpoint_leaves_the_old_run_untouched(tmp_path, repo_root):
    old = tmp_path / "old"
    old.mkdir()
    (old / "run.mcap").write_bytes(b"old recording")
    run = SilRun(controller="mpc", setpoint=(1.3, 5.25, 6.0, 1.0), out=old, overwrite=True)

    assert run_sil(run, repo_root) == EXIT_REFUSED
    assert (old / "run.mcap").read_bytes() == b"old recording"
    assert sorted(p.name for p in old.iterdir()) == ["run.mcap"]


def test_a_non_empty_out_is_refused_without_overwrite(tmp_path, repo_root, capsys):
    old = tmp_path / "old"
    old.mkdir()
    (old / "kpis.json").write_text("{}")
    run = SilRun(controller="mpc", setpoint=NOMINAL_SETPOINT, out=old)

    assert run_sil(run, repo_root) == EXIT_REFUSED
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"sil: --out refused: {old} is not empty (1 entries, e.g. kpis.json); "
                   f"give a new folder, or --overwrite to replace the run in it"]
    assert (old / "kpis.json").read_text() == "{}"


def _old_run(folder: Path) -> None:
    (folder / "logs").mkdir(parents=True)
    for name in ("run.mcap", "kpis.json", "pids.json", "p_cc.png", "logs/plant.log"):
        (folder / name).write_text("old")


def test_overwrite_clears_the_old_runs_files_first(tmp_path):
    out = tmp_path / "run"
    _old_run(out)

    prepare_run_folder(out, overwrite=True)
    assert out.is_dir() and not list(out.iterdir())


@pytest.mark.parametrize("foreign", ["notes.txt", "record/", "logs/notes.txt"])
def test_overwrite_never_deletes_what_no_run_writes(tmp_path, foreign):
    out = tmp_path / "run"
    _old_run(out)
    target = out / foreign.rstrip("/")
    target.mkdir() if foreign.endswith("/") else target.write_text("mine")

    with pytest.raises(OutputFolderError, match="which no run writes"):
        prepare_run_folder(out, overwrite=True)
    assert target.exists() and (out / "run.mcap").exists()


def test_an_empty_or_new_out_is_made(tmp_path):
    (tmp_path / "empty").mkdir()
    for out in (tmp_path / "empty", tmp_path / "new" / "deeper"):
        prepare_run_folder(out, overwrite=False)
        assert out.is_dir()


@pytest.mark.parametrize(("make", "match"), [
    (lambda t: (t / "file").write_text("x") and t / "file", "exists and is not a directory"),
    (lambda t: (t / "file").write_text("x") and t / "file" / "run", "is a file"),
    (lambda t: Path("/sys/lpre-sil-test/run"), "cannot be written"),
], ids=["a-file", "under-a-file", "read-only"])
def test_an_unusable_out_is_one_error_line(tmp_path, make, match):
    out = make(tmp_path)
    with pytest.raises(OutputFolderError, match=match) as err:
        prepare_run_folder(out, overwrite=False)
    assert "\n" not in str(err.value)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only mode directory")
def test_a_read_only_folder_is_refused_before_anything_is_made(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o555)
    with pytest.raises(OutputFolderError, match="is read-only"):
        check_output_folder(ro / "run")


# --- the scripts' option types ---------------------------------------------------------


@pytest.mark.parametrize(("kind", "text", "value"), [
    (int64, "-1", -1),
    (int64, str(2**63 - 1), 2**63 - 1),
    (int64, str(-(2**63)), -(2**63)),
    (finite_float, "1e300", 1e300),
    (positive_float, "0.7", 0.7),
    (nonnegative_float, "0", 0.0),
    (nonnegative_int, "0", 0),
    (positive_int, "3", 3),
    (ros_domain_id, "232", 232),
    (ros_domain_id, "0", 0),
], ids=lambda v: v.__name__ if callable(v) else str(v))
def test_option_types_accept_good_values(kind, text, value):
    assert kind(text) == value


@pytest.mark.parametrize(("kind", "text", "match"), [
    (int64, str(2**63), "int64"),
    (int64, str(-(2**63) - 1), "int64"),
    (int64, "1.5", "an integer"),
    (finite_float, "nan", "a finite number"),
    (finite_float, "inf", "a finite number"),
    (finite_float, "x", "a number"),
    (positive_float, "0", "> 0"),
    (positive_float, "-inf", "a finite number"),
    (nonnegative_float, "-1", ">= 0"),
    (nonnegative_int, "-1", ">= 0"),
    (positive_int, "0", ">= 1"),
    (ros_domain_id, "-1", "0..232"),
    (ros_domain_id, "233", "0..232"),
    (float_above(1.5, " s"), "1.5", "> 1.5 s"),
], ids=lambda v: v.__name__ if callable(v) else str(v))
def test_option_types_refuse_bad_values(kind, text, match):
    with pytest.raises(argparse.ArgumentTypeError, match=match):
        kind(text)


@pytest.mark.parametrize(("content", "match"), [
    (None, "cannot read"),
    ("root:x:0:0:root:/root:/bin/bash\n", "not a ROS 2 parameters file"),
    ("lpre_player:\n  rate: 2.0\n", "has no 'ros__parameters' mapping"),
    ("a: [1, 2\n", "not a YAML file"),
    (b"\xff\xfe\x00", "cannot read"),
], ids=["missing", "passwd-like", "no-ros-parameters", "broken-yaml", "binary"])
def test_a_params_file_that_is_not_one_is_refused(tmp_path, content, match):
    path = tmp_path / "p.yaml"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(argparse.ArgumentTypeError, match=match):
        ros_params_file(str(path))


def test_a_params_file_is_accepted(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    rate: 2.0\n")
    assert ros_params_file(str(path)) == str(path)


def test_the_parser_error_is_one_line_and_exit_2(capsys):
    parser = ArgumentParser(prog="x.py")
    parser.add_argument("--seed", type=int64)
    with pytest.raises(SystemExit) as done:
        parser.parse_args(["--seed", str(2**64)])
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("x.py: error: argument --seed: ")


# --- the run's domain and watch: made first, used once -------------------------------

SIL_MAIN_ORDER = """
import contextlib, json, sys
sys.path.insert(0, "scripts")
import sil

seen = {"at_session": None, "parsed_after": None}

@contextlib.contextmanager
def session(env_value):
    seen["at_session"] = sorted(m for m in ("numpy", "lpre_plant.graph.contract",
                                            "lpre_preproc.equilibrium") if m in sys.modules)
    yield "the session"

def run_from_options(args, got):
    seen["parsed_after"] = seen["at_session"] is not None and args.point == "minimum"
    seen["session"] = got
    return 0

sil.graph_session = session
sil.run_from_options = run_from_options
assert sil.main(["--point", "minimum", "--out", sys.argv[1]]) == 0
print(json.dumps(seen))
"""


def test_sil_py_makes_the_watch_before_numpy_and_parses_after(repo_root, tmp_path):
    """The plant may start only once the watch is DISCOVERY_SETTLE_S old: sil.py opens
    the run's domain and watch before it imports numpy, the contract or the
    preprocessor, and parses its options, which need them, after."""
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-c", SIL_MAIN_ORDER, str(tmp_path / "out")],
                         cwd=repo_root, capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    seen = json.loads(res.stdout)
    assert seen == {"at_session": [], "parsed_after": True, "session": "the session"}


SIL_NO_RUN = """
import sys
sys.path.insert(0, "scripts")
import sil

def session(env_value):
    raise AssertionError("a session for an option that runs nothing")

sil.graph_session = session
sys.exit(sil.main(sys.argv[1:]))
"""


@pytest.mark.parametrize("option", ["--help", "-h", "--list-scenarios"])
def test_help_and_the_scenario_list_reserve_no_domain(repo_root, option):
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-c", SIL_NO_RUN, option], cwd=repo_root,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert ("--list-scenarios" in res.stdout and "usage:" in res.stdout) \
        == (option != "--list-scenarios")
    assert ("turbine_loss_h " in res.stdout) == (option == "--list-scenarios")  # a scenario


def test_run_sil_runs_the_graph_on_the_session_it_is_given(tmp_path, repo_root, monkeypatch):
    from lpre_controller.bench import sil_graph
    from lpre_controller.bench.graph_processes import GraphSession

    watch = object()  # stands in for the PublisherWatch: only passed on
    monkeypatch.setattr(sil_graph, "graph_session",
                        lambda *a: pytest.fail("run_sil opened a session of its own"))
    seen = {}

    def run_graph(graph, run, params, bag, signals, foreign):
        seen.update(domain=graph.env["ROS_DOMAIN_ID"], watch=foreign.watch)
        return "stopped by the test"

    monkeypatch.setattr(sil_graph, "_run_graph", run_graph)

    assert run_sil(_run(tmp_path / "out"), repo_root, GraphSession(77, watch)) == 1
    assert seen == {"domain": "77", "watch": watch}


def test_without_a_session_a_refused_run_opens_none(tmp_path, repo_root, monkeypatch):
    from lpre_controller.bench import sil_graph

    monkeypatch.setattr(sil_graph, "graph_session",
                        lambda *a: pytest.fail("a session opened before the refusal"))

    assert run_sil(_run(tmp_path / "out", handover_s=0.3), repo_root) == EXIT_REFUSED
    assert not (tmp_path / "out").exists()


def test_the_nodes_get_the_discovery_profile_and_the_watch_does_not(tmp_path, monkeypatch):
    from lpre_controller.bench import sil_graph
    from lpre_controller.bench.graph_processes import MIDDLEWARE_ENV

    monkeypatch.delenv(sil_graph.FASTDDS_PROFILES_ENV, raising=False)
    profile = tmp_path / "nodes.xml"

    env = sil_graph._graph_environment(7, profile)
    assert env[sil_graph.FASTDDS_PROFILES_ENV] == str(profile) and env["ROS_DOMAIN_ID"] == "7"
    assert sil_graph.FASTDDS_PROFILES_ENV not in MIDDLEWARE_ENV  # the watch's: the default
    assert "<nanosec>250000000</nanosec>" in sil_graph.NODE_DISCOVERY_PROFILE
    monkeypatch.setenv(sil_graph.FASTDDS_PROFILES_ENV, "/somewhere/own.xml")
    assert sil_graph._graph_environment(7, profile)[sil_graph.FASTDDS_PROFILES_ENV] \
        == "/somewhere/own.xml"  # a profile of the user's own is kept


def test_the_nodes_get_one_blas_thread_unless_told_otherwise(monkeypatch):
    """A process started with the nodes' environment runs numpy's OpenBLAS on one thread
    (a second one spun on the other core after each product the controller made); a
    count the user set is kept."""
    from lpre_controller.bench import sil_graph

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    probe = ("import json, numpy, threadpoolctl; print(json.dumps(sorted({i['internal_api']: "
             "i['num_threads'] for i in threadpoolctl.threadpool_info()}.items())))")

    def threads(env: dict[str, str]) -> list:
        out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                             text=True, timeout=60, check=True)
        return json.loads(out.stdout)

    assert threads(sil_graph._graph_environment(7)) == [["openblas", 1]]
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    env = sil_graph._graph_environment(7)
    assert env["OPENBLAS_NUM_THREADS"] == "2" and env["OMP_NUM_THREADS"] == "1"
