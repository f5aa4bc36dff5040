"""The SIL launcher's pieces that need no ROS: setpoint choice, the nodes' shared
parameters, the package's parameter file, and starting, watching and stopping
processes by PID (plain Python processes stand in for the nodes)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from lpre_controller.bench.operating_points import NOMINAL_SETPOINT, THROTTLE_END_S
from lpre_controller.bench.sil_graph import (
    GraphProcesses,
    SilRun,
    run_parameters,
    run_setpoint,
    sil_params_file,
)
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
    params = run_parameters(_run(tmp_path))

    assert params["seed"] == -1 and params["mode"] == "lockstep"
    assert params["extra_subscribers"] == 1  # the recorder
    assert len(params["start_sections"]) == 5
    assert all(isinstance(v, float) for v in params["start_sections"])
    assert "t_end_s" not in params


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
    with pytest.raises(RuntimeError, match="failing did not log 'never' within 30.0 s"):
        graph.wait_for_log("failing", "never", timeout_s=30.0)

    assert graph.first_failure() == ("failing", 3)
    graph.stop_all(grace_s=2.0)
    assert all(p.poll() is not None for p in graph.procs.values())
    assert graph.procs["sleeper"].returncode != 0  # ended by the signal
