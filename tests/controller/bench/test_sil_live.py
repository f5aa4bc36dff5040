"""scripts/sil.py --live: the launcher starts the live view with the graph; a Foxglove
client that connects during the run sees every graph topic advertised with its ROS 2
schema and receives /lpre/state as it was recorded; a run that nobody watches still
finishes, and the live view stops with the graph."""

from __future__ import annotations

import contextlib
import json
import re
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray
from websockets.exceptions import ConnectionClosed

from foxglove_client import FoxgloveClient
from lpre_plant.graph import contract as itf
from lpre_plant.recording.reader import read_vectors
from rosproc import HELPERS

pytestmark = [pytest.mark.ros, pytest.mark.e2e]

ROOT = HELPERS.parent.parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _launch(env, out, port, *extra):
    return subprocess.Popen([sys.executable, str(ROOT / "scripts" / "sil.py"), "--controller",
                             "lqr", "--out", str(out), "--no-report", "--live", str(port),
                             *extra], env=env, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def test_a_client_watches_the_run_live_and_gets_what_is_recorded(ros_env, tmp_path):
    port = _free_port()
    proc = _launch(ros_env, tmp_path / "live", port)
    lines = []
    assert proc.stdout is not None
    for line in proc.stdout:  # the launcher says where to connect before the plant starts
        lines.append(line)
        if "live view: ws://" in line:
            break
    url = re.search(r"(ws://\S+)", lines[-1]).group(1)
    assert url == f"ws://127.0.0.1:{port}", lines
    client = FoxgloveClient(url)
    try:
        client.pump(lambda: itf.TOPIC_STATE in client.channels, 20.0)
        client.pump_for(0.5)
        graph_topics = set(itf.recorded_topics())  # what the recording holds
        assert graph_topics <= set(client.channels)
        assert itf.TOPIC_ANGLES_PERIOD not in client.channels
        for topic in graph_topics:  # each with the ROS 2 message definition the app decodes
            channel = client.channels[topic]
            assert channel["encoding"] == "cdr" and channel["schemaEncoding"] == "ros2msg"
            assert channel["schemaName"] in ("std_msgs/msg/Float64MultiArray",
                                             "rosgraph_msgs/msg/Clock"), channel
            assert channel["schema"].strip(), topic
        client.subscribe([itf.TOPIC_STATE])
        # read while the run goes; the server closes the connection when the graph stops
        with contextlib.suppress(ConnectionClosed):
            client.pump(lambda: proc.poll() is not None, 300.0)
        rest = proc.communicate(timeout=60)[0]
    finally:
        client.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, "".join(lines) + rest
    recorded = read_vectors(tmp_path / "live" / "run.mcap")[itf.TOPIC_STATE]
    by_stamp = {round(t * 1e9): row for t, row in zip(recorded.t, recorded.data, strict=True)}
    got = client.received(itf.TOPIC_STATE)
    assert len(got) >= 100, f"only {len(got)} states reached the client"
    for log_time, data in got:
        t, values = itf.unpack(deserialize_message(data, Float64MultiArray), itf.STATE_NAMES)
        assert log_time == round(t * 1e9)
        np.testing.assert_array_equal(values, by_stamp[log_time])
    closed = [json.loads(s) for s in (tmp_path / "live" / "logs" / "live_view.log")
              .read_text().splitlines() if s.startswith("{") and '"closed"' in s]
    assert closed, "the live view did not stop cleanly with the graph"


def test_a_run_nobody_watches_still_finishes(ros_env, tmp_path):
    t0 = time.monotonic()
    proc = _launch(ros_env, tmp_path / "alone", _free_port(), "--from", "1.5", "--t-end", "1.8")
    text, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, text
    assert "live view: ws://127.0.0.1:" in text
    pids = json.loads((tmp_path / "alone" / "pids.json").read_text())
    assert "live_view" in pids
    assert time.monotonic() - t0 < 300
