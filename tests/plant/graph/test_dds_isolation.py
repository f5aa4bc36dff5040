"""Two rclpy processes talk on a test-private ROS domain, and nobody else hears them."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest

from dds_peer import TICK_S, expected_values
from lpre_plant.graph import contract
from rosproc import HELPERS, stop

PEER = HELPERS / "dds_peer.py"
START_TIMEOUT_S = 30.0
# How long the listener on the other domain keeps listening while the
# publisher is known to be sending.
QUIET_WINDOW_S = 3.0


def test_ros_env_isolates_the_domain(ros_env_factory):
    first, second = ros_env_factory(), ros_env_factory()

    assert first["ROS_DOMAIN_ID"] != second["ROS_DOMAIN_ID"]
    for env in (first, second):
        assert 1 <= int(env["ROS_DOMAIN_ID"]) <= 100
        assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
        assert env["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
        assert "ROS_LOCALHOST_ONLY" not in env


@pytest.mark.ros
@pytest.mark.slow
def test_packed_messages_cross_processes_on_own_domain_only(ros_env_factory, ros_processes):
    env = ros_env_factory()
    other_env = ros_env_factory()
    names = contract.STATE_NAMES

    listener = ros_processes([PEER, "sub", "--max-messages", "5"], env)
    outsider = ros_processes([PEER, "sub"], other_env)
    listener.wait_for_event("ready", START_TIMEOUT_S)
    outsider.wait_for_event("ready", START_TIMEOUT_S)
    talker = ros_processes([PEER, "pub", "--period-s", "0.05"], env)

    done = listener.wait_for_event("done", START_TIMEOUT_S)
    assert done["count"] == 5
    assert stop(listener) == 0
    assert listener.events("bad") == []
    times = []
    for msg in listener.events("msg"):
        t = msg["t"]
        times.append(t)
        assert t == pytest.approx(round(t / TICK_S) * TICK_S, abs=1e-12)
        np.testing.assert_array_equal(msg["values"], expected_values(t, len(names)))
    assert times == sorted(times) and len(set(times)) == 5

    # The talker is demonstrably publishing; the outsider must still hear nothing.
    time.sleep(QUIET_WINDOW_S)
    assert talker.returncode is None, talker.transcript()
    assert stop(outsider) == 0
    assert outsider.events("msg") == [] and outsider.events("bad") == []
    assert outsider.events("done") == [{"event": "done", "role": "sub", "count": 0}]

    assert stop(talker) == 0
    (talker_done,) = talker.events("done")
    assert talker_done["count"] >= 5


IGNORE_SIGNALS = "import signal, time; {}; print('ready', flush=True); time.sleep(60)"


@pytest.mark.parametrize(
    ("ignored", "expected_returncode"),
    [
        pytest.param((), -signal.SIGINT, id="sigint-is-enough"),
        pytest.param(("SIGINT",), -signal.SIGTERM, id="sigint-ignored-then-sigterm"),
        pytest.param(("SIGINT", "SIGTERM"), -signal.SIGKILL, id="both-ignored-then-sigkill"),
    ],
)
def test_stop_escalates_by_pid(ros_env, ros_processes, ignored, expected_returncode):
    # SIG_DFL for SIGINT, so the first step ends the process by the signal itself.
    setup = "; ".join(
        [f"signal.signal(signal.{name}, signal.SIG_IGN)" for name in ignored]
        or ["signal.signal(signal.SIGINT, signal.SIG_DFL)"]
    )
    proc = ros_processes(["-c", IGNORE_SIGNALS.format(setup)], ros_env)
    proc.wait_for_line(lambda line: line == "ready", START_TIMEOUT_S)

    started = time.monotonic()
    returncode = stop(proc, sigint_timeout_s=0.5, sigterm_timeout_s=0.5)

    assert returncode == expected_returncode
    assert time.monotonic() - started < 5.0
