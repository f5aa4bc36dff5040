"""Topic-level tests of the preprocessor node, run as its own process on a private domain.

The test client (an rclpy context in this process, on the same reserved
ROS domain, localhost discovery) sets the `setpoint` parameter through the
standard rcl_interfaces/srv/SetParameters service, reads the read-only
`reference.*` parameters with GetParameters and listens to the latched
/lpre/reference, as a controller would.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator

import numpy as np
import pytest
import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray

from lpre_plant.graph import contract as itf
from lpre_preproc.equilibrium import Preprocessor
from rosproc import stop

pytestmark = pytest.mark.ros

NODE = ["-m", "lpre_preproc.preproc_node"]
START_TIMEOUT_S = 30.0
CALL_TIMEOUT_S = 10.0
QUIET_S = 1.5  # how long "nothing new is published" is watched


@pytest.fixture(scope="module")
def library() -> Preprocessor:
    """The same core object in this process, for the expected references."""
    return Preprocessor()


class Client:
    """A test-side rclpy node: parameter services of /lpre_preproc and reference listeners."""

    def __init__(self, domain: int) -> None:
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node("preproc_test_client", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.set_client = self.node.create_client(SetParameters, "/lpre_preproc/set_parameters")
        self.get_client = self.node.create_client(GetParameters, "/lpre_preproc/get_parameters")
        self.setpoint_pub = self.node.create_publisher(
            Float64MultiArray, itf.TOPIC_SETPOINT, itf.qos_for(itf.TOPIC_SETPOINT).to_rclpy())

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def listen(self) -> list[tuple[float, np.ndarray]]:
        """A new (late-joining) subscriber of /lpre/reference; returns its growing list."""
        got: list[tuple[float, np.ndarray]] = []

        def on_msg(msg: Float64MultiArray) -> None:
            got.append(itf.unpack(msg, itf.REFERENCE_NAMES, topic=itf.TOPIC_REFERENCE))

        self.node.create_subscription(Float64MultiArray, itf.TOPIC_REFERENCE, on_msg,
                                      itf.qos_for(itf.TOPIC_REFERENCE).to_rclpy())
        return got

    def spin_until(self, done, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def _call(self, client, request):
        assert client.wait_for_service(timeout_sec=START_TIMEOUT_S), "no parameter service"
        future = client.call_async(request)
        assert self.spin_until(future.done, CALL_TIMEOUT_S), "parameter call timed out"
        return future.result()

    def set_parameter(self, name: str, value: ParameterValue):
        request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=value)])
        (result,) = self._call(self.set_client, request).results
        return result

    def set_setpoint(self, values):
        return self.set_parameter("setpoint", ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=list(values)))

    def get_parameter(self, name: str):
        (value,) = self._call(self.get_client, GetParameters.Request(names=[name])).values
        return value


@pytest.fixture
def client(ros_env) -> Iterator[Client]:
    c = Client(int(ros_env["ROS_DOMAIN_ID"]))
    try:
        yield c
    finally:
        c.close()


@pytest.fixture(autouse=True)
def _client_discovery(monkeypatch, ros_env):
    """The in-process client discovers like the child processes: this host only."""
    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "RMW_IMPLEMENTATION"):
        monkeypatch.setenv(key, ros_env[key])
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)


@contextlib.contextmanager
def running_node(ros_processes, ros_env, *args: str):
    proc = ros_processes([*NODE, *args], ros_env)
    try:
        yield proc
    finally:
        assert stop(proc) == 0, proc.transcript()


def latest(got):
    assert got, "no reference received"
    return got[-1]


@pytest.mark.slow
def test_reference_is_latched_and_follows_the_setpoint_parameter(
    ros_processes, ros_env, client, library
):
    with running_node(ros_processes, ros_env):
        first = client.listen()
        assert client.spin_until(lambda: first, START_TIMEOUT_S), "no start-up reference"
        t, ref = latest(first)
        assert t == 0.0  # simulation time: no /clock yet
        np.testing.assert_allclose(ref, library.reference.as_vector(), rtol=0, atol=1e-12)

        result = client.set_setpoint([0.8, 5.25, 6.0, 1.0])
        assert result.successful, result.reason
        assert client.spin_until(lambda: len(first) == 2, CALL_TIMEOUT_S)
        expected = library.equilibrium((0.8, 5.25, 6.0, 1.0)).as_vector()
        np.testing.assert_allclose(latest(first)[1], expected, rtol=0, atol=1e-12)

        late = client.listen()  # joins after the publication: still gets it (depth 1)
        assert client.spin_until(lambda: late, CALL_TIMEOUT_S)
        assert len(late) == 1
        np.testing.assert_allclose(late[0][1], expected, rtol=0, atol=1e-12)

        x_r = client.get_parameter("reference.x_r").double_array_value
        np.testing.assert_allclose(x_r, expected[:12], rtol=0, atol=1e-12)
        assert client.get_parameter("reference.residual").double_value < 1e-8


@pytest.mark.parametrize(
    ("value", "match"),
    [
        pytest.param([1.3, 5.25, 6.0, 1.0], "needs A_VGH open to 176 %", id="valve-beyond-full"),
        pytest.param([1.0, 5.25, 6.0, 2.5], "MR_GG_r 2.5 is outside 0.8..1.2", id="outside"),
        pytest.param([1.0, 5.25, math.nan, 1.0], "must be finite", id="nan"),
        pytest.param([1.0, 5.25], "must have 4 elements", id="two-elements"),
        pytest.param([1.0, 5.0, 6.0, 1.0], "breaks operational limits", id="overspeed"),
    ],
)
@pytest.mark.slow
def test_refused_setpoint_publishes_nothing_and_keeps_the_reference(
    ros_processes, ros_env, client, library, value, match
):
    with running_node(ros_processes, ros_env):
        got = client.listen()
        assert client.spin_until(lambda: got, START_TIMEOUT_S)
        assert client.set_setpoint([0.9, 5.25, 6.0, 1.0]).successful
        assert client.spin_until(lambda: len(got) == 2, CALL_TIMEOUT_S)
        good = library.equilibrium((0.9, 5.25, 6.0, 1.0)).as_vector()

        result = client.set_setpoint(value)
        assert not result.successful
        assert match in result.reason
        client.spin_for(QUIET_S)
        assert len(got) == 2  # nothing new published

        setpoint = client.get_parameter("setpoint").double_array_value
        assert list(setpoint) == [0.9, 5.25, 6.0, 1.0]
        kept = client.get_parameter("reference.u_r").double_array_value
        np.testing.assert_allclose(kept, good[12:], rtol=0, atol=1e-12)
        late = client.listen()
        assert client.spin_until(lambda: late, CALL_TIMEOUT_S)
        np.testing.assert_allclose(late[0][1], good, rtol=0, atol=1e-12)


def test_reference_parameters_are_read_only(ros_processes, ros_env, client):
    with running_node(ros_processes, ros_env):
        result = client.set_parameter("reference.u_r", ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[1.0] * 5))
        assert not result.successful
        assert "read-only" in result.reason
        result = client.set_parameter("setpoint", ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value="nominal"))
        assert not result.successful  # wrong type, refused by rclpy's own check


def test_setpoint_topic_goes_through_the_same_path(ros_processes, ros_env, client, library):
    with running_node(ros_processes, ros_env):
        got = client.listen()
        assert client.spin_until(lambda: got, START_TIMEOUT_S)
        assert client.spin_until(lambda: client.setpoint_pub.get_subscription_count() > 0,
                                 START_TIMEOUT_S)

        bad = itf.pack(0.0, [1.3, 5.25, 6.0, 1.0], itf.SETPOINT_NAMES)  # infeasible
        client.setpoint_pub.publish(bad)
        malformed = itf.pack(0.0, [0.9, 5.25, 6.0, 1.0], ["p", "a", "b", "c"])  # wrong labels
        client.setpoint_pub.publish(malformed)
        client.spin_for(QUIET_S)
        assert len(got) == 1

        client.setpoint_pub.publish(itf.pack(0.0, [1.1, 5.25, 6.0, 1.0], itf.SETPOINT_NAMES))
        assert client.spin_until(lambda: len(got) == 2, CALL_TIMEOUT_S)
        expected = library.equilibrium((1.1, 5.25, 6.0, 1.0)).as_vector()
        np.testing.assert_allclose(latest(got)[1], expected, rtol=0, atol=1e-12)
        setpoint = client.get_parameter("setpoint").double_array_value
        assert list(setpoint) == [1.1, 5.25, 6.0, 1.0]


def test_start_up_setpoint_is_used_and_a_refused_one_stops_the_node(
    ros_processes, ros_env, client, library
):
    with running_node(ros_processes, ros_env, "--ros-args", "-p",
                      "setpoint:=[0.7, 5.25, 6.0, 1.0]"):
        got = client.listen()
        assert client.spin_until(lambda: got, START_TIMEOUT_S)
        expected = library.equilibrium((0.7, 5.25, 6.0, 1.0)).as_vector()
        np.testing.assert_allclose(latest(got)[1], expected, rtol=0, atol=1e-12)

    refused = ros_processes([*NODE, "--ros-args", "-p", "setpoint:=[1.3, 5.25, 6.0, 1.0]"],
                            ros_env)
    deadline = time.monotonic() + START_TIMEOUT_S
    while refused.returncode is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert refused.returncode == 2, refused.transcript()
    stop(refused)
    assert any("needs A_VGH open to 176 %" in line for line in refused.stderr_lines)
