"""The process around every node (`node_support.run_node`) and the run mode.

In process: the exit codes and one-line messages of `run_node`, with stand-in
`make` / `serve` callables (an rclpy context, but no node: nothing goes on
the network). As processes: every node of the graph started with a bad
`mode` ends at once with exit 2 and one stderr line naming the parameter,
without a traceback.
"""

from __future__ import annotations

import time

import pytest
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter

from lpre_plant.errors import ParameterError, RecordingError
from lpre_plant.graph.node_support import (
    EXIT_BAD_PARAMETER,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    run_node,
)
from lpre_plant.model.run_config import RunMode, parse_run_mode
from rosproc import stop

MODE_MESSAGE = "parameter mode must be 'lockstep' or 'realtime', got 'bogus'"


@pytest.mark.parametrize("value", ["lockstep", "realtime", RunMode.REALTIME])
def test_parse_run_mode_accepts_the_two_modes(value):
    assert parse_run_mode(value) == RunMode(value)


@pytest.mark.parametrize("value", ["bogus", "", "LOCKSTEP", 3, None])
def test_parse_run_mode_refuses_anything_else_naming_the_parameter(value):
    with pytest.raises(ParameterError, match=r"^parameter mode must be 'lockstep' or 'realtime'"):
        parse_run_mode(value)


class _Stand:
    """A stand-in node: counts destroy_node calls."""

    destroyed = 0

    def destroy_node(self) -> None:
        _Stand.destroyed += 1


def _raise(err: BaseException):
    def raiser(*_args):
        raise err

    return raiser


def _run(make, serve, **kw) -> int:
    return run_node("lpre_test", make, serve, [], signal_handlers=False, **kw)


@pytest.mark.ros
@pytest.mark.parametrize(
    "err",
    [
        ParameterError("parameter seed must be an integer,\n got 'x'"),
        ValueError("need 0 <= t_start < t_end"),
        InvalidParameterTypeException(Parameter("mode", value=3), Parameter.Type.STRING),
    ],
    ids=["parameter-error", "value-error", "rclpy-type"],
)
def test_a_bad_parameter_is_one_line_and_exit_2(capsys, err):
    assert _run(_raise(err), _raise(AssertionError("not served"))) == EXIT_BAD_PARAMETER
    one_line = " ".join(str(err).split())
    assert capsys.readouterr().err.splitlines() == [f"lpre_test: bad parameter: {one_line}"]


@pytest.mark.ros
def test_serve_code_on_stop_and_cleanup(capsys):
    _Stand.destroyed = 0
    assert _run(_Stand, lambda node: None) == EXIT_OK
    assert _run(_Stand, lambda node: 4) == 4
    # on_stop's code counts only when the run itself had none
    assert _run(_Stand, lambda node: None, on_stop=lambda node: EXIT_FAILED) == EXIT_FAILED
    assert _run(_Stand, lambda node: 4, on_stop=lambda node: EXIT_FAILED) == 4
    assert _Stand.destroyed == 4
    assert capsys.readouterr().err == ""


@pytest.mark.ros
def test_failures_are_one_line_and_exit_1_and_others_propagate(capsys):
    _Stand.destroyed = 0
    boom = RecordingError("refusing to overwrite x.mcap")
    assert _run(_Stand, _raise(boom), failures=(RecordingError,)) == EXIT_FAILED
    assert _run(_raise(boom), _raise(AssertionError), failures=(RecordingError,)) == EXIT_FAILED
    assert capsys.readouterr().err.splitlines() == [
        "lpre_test: error: refusing to overwrite x.mcap"] * 2
    with pytest.raises(RecordingError):  # not one of its failures: a bug, with its traceback
        _run(_Stand, _raise(boom))
    assert _Stand.destroyed == 2  # the node is destroyed whatever happens


@pytest.mark.ros
@pytest.mark.parametrize("err", [KeyboardInterrupt(), ExternalShutdownException()],
                         ids=["keyboard-interrupt", "external-shutdown"])
def test_an_interrupt_exits_with_the_nodes_interrupted_code(err):
    assert _run(_Stand, _raise(err)) == EXIT_INTERRUPTED
    assert _run(_Stand, _raise(err), interrupted=EXIT_OK) == EXIT_OK


# (what, module, node name, extra parameters): every node of the graph
NODES = [
    ("plant", "lpre_plant.plant_node", "lpre_plant", []),
    ("actuator", "lpre_plant.actuator_node", "lpre_actuator", []),
    ("conversion", "lpre_plant.conversion_node", "lpre_conversion", []),
    ("controller", "lpre_controller.controller_node", "lpre_controller", []),
    ("throttle", "lpre_controller.throttle_node", "lpre_throttle", []),
    ("preprocessor", "lpre_preproc.preproc_node", "lpre_preproc", []),
    ("recorder", "lpre_plant.recording.recorder_node", "lpre_recorder", ["output"]),
    ("player", "lpre_plant.recording.player_node", "lpre_player", []),
]


def _wait_exit(proc, timeout_s: float = 60.0) -> int:
    deadline = time.monotonic() + timeout_s
    while proc.returncode is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.returncode is not None, proc.transcript()
    return stop(proc)  # reaps it and collects the rest of its output


@pytest.mark.ros
@pytest.mark.parametrize(("module", "name", "extra"), [n[1:] for n in NODES],
                         ids=[n[0] for n in NODES])
def test_every_node_refuses_a_bad_mode_with_one_line_and_exit_2(
        ros_processes, ros_env, tmp_path, module, name, extra):
    params = ["-p", "mode:=bogus"]
    if "output" in extra:
        params += ["-p", f"output:={tmp_path / 'x.mcap'}"]
    proc = ros_processes(["-m", module, "--ros-args", *params], ros_env)
    assert _wait_exit(proc) == EXIT_BAD_PARAMETER, proc.transcript()
    assert proc.stderr_lines == [f"{name}: bad parameter: {MODE_MESSAGE}"], proc.transcript()
    assert not list(tmp_path.iterdir())  # nothing written


@pytest.mark.ros
def test_a_mode_of_the_wrong_type_is_refused_by_rclpy_with_exit_2(ros_processes, ros_env):
    proc = ros_processes(["-m", "lpre_plant.plant_node", "--ros-args", "-p", "mode:=3"],
                         ros_env)
    assert _wait_exit(proc) == EXIT_BAD_PARAMETER, proc.transcript()
    (line,) = proc.stderr_lines
    assert line.startswith("lpre_plant: bad parameter: ") and "'mode'" in line
