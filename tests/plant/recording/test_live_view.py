"""The live view (lpre_plant.recording.live_view, live_view_node): a real WebSocket client
(the `websockets` package, speaking the Foxglove protocol as the app does) sees every
topic of the graph advertised with its ROS 2 schema, receives the CDR bytes it
subscribes to at their simulation time and the named JSON fields, and the server binds
loopback only unless told."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from foxglove_client import FoxgloveClient
from lpre_plant.errors import ParameterError
from lpre_plant.graph import contract as itf
from lpre_plant.recording.layout import msgtype_for
from lpre_plant.recording.live_view import (
    DEFAULT_TOPICS,
    LiveView,
    LiveViewSettings,
    check_bind_host,
    named_topic,
)
from lpre_plant.recording.reader import read_vectors
from lpre_plant.recording.schemas import message_definition
from recording_files import ns, vector_bytes
from recording_peer import clock_message, expected_values
from rosproc import HELPERS, stop

REPO = HELPERS.parent.parent
PEER = HELPERS / "recording_peer.py"
RECORD = REPO / "scripts" / "record.py"
START_TIMEOUT_S = 30.0
def _view(**settings) -> LiveView:
    return LiveView(LiveViewSettings(port=0, **settings))


def _wait_wanted(view: LiveView, topics, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not set(topics) <= view.wanted():
        assert time.monotonic() < deadline, f"never watched: {set(topics) - view.wanted()}"
        time.sleep(0.01)


@pytest.fixture
def served():
    view = _view()
    client = FoxgloveClient(view.url)
    client.pump(lambda: len(client.channels) >= 2 * len(DEFAULT_TOPICS) - 1, 10.0)
    yield view, client
    client.close()
    view.close()


def test_every_topic_is_advertised_with_its_ros2_schema_and_a_named_json_channel(served):
    view, client = served
    for topic in DEFAULT_TOPICS:
        channel = client.channels[topic]
        assert channel["encoding"] == "cdr"
        assert channel["schemaEncoding"] == "ros2msg"
        assert channel["schemaName"] == msgtype_for(topic)
        assert channel["schema"] == message_definition(msgtype_for(topic))
    assert re.search(r"^float64\[\] +data", client.channels[itf.TOPIC_STATE]["schema"], re.M)
    assert named_topic(itf.TOPIC_CLOCK) not in client.channels  # /clock is no vector
    assert itf.TOPIC_ANGLES_PERIOD not in DEFAULT_TOPICS  # the per-tick angles are shown
    for topic in DEFAULT_TOPICS[1:]:
        entry = itf.VECTOR_TOPICS[topic]
        channel = client.channels[named_topic(topic)]
        assert channel["encoding"] == "json" and channel["schemaEncoding"] == "jsonschema"
        schema = json.loads(channel["schema"])
        assert list(schema["properties"]) == ["t", *entry.names]
    assert set(view.advertised()) == set(client.channels)


def test_a_subscribed_topic_gets_the_bytes_at_their_stamp_and_the_named_fields(served):
    view, client = served
    state, named = itf.TOPIC_STATE, named_topic(itf.TOPIC_STATE)
    assert view.wanted() == frozenset()
    client.subscribe([state, named])
    _wait_wanted(view, [state])
    stamps = [1.5, 1.501, 1.502]
    sent = {t: vector_bytes(state, t) for t in stamps}
    for t in stamps:
        view.forward(state, sent[t])
        view.forward(itf.TOPIC_OUTPUTS, vector_bytes(itf.TOPIC_OUTPUTS, t))  # nobody watches
    client.pump(lambda: len(client.received(named)) == 3, 5.0)
    assert client.received(state) == [(ns(t), sent[t]) for t in stamps]
    for (log_time, data), t in zip(client.received(named), stamps, strict=True):
        doc = json.loads(data)
        assert log_time == ns(t) and doc["t"] == t
        assert list(doc) == ["t", *itf.STATE_NAMES]
        np.testing.assert_array_equal([doc[n] for n in itf.STATE_NAMES],
                                      expected_values(state, t))
    assert client.received(itf.TOPIC_OUTPUTS) == []
    assert view.forwarded == {state: 3} and view.named_sent == {state: 3}


def test_a_message_the_contract_refuses_is_forwarded_raw_but_not_named(served):
    view, client = served
    state, named = itf.TOPIC_STATE, named_topic(itf.TOPIC_STATE)
    client.subscribe([state, named])
    _wait_wanted(view, [state])
    bad = Float64MultiArray(data=[1.6, *expected_values(state, 1.6)])
    bad.layout.dim = [MultiArrayDimension(label="t,wrong", size=13, stride=13)]
    raw = serialize_message(bad)
    view.forward(state, raw)
    view.forward(state, vector_bytes(state, 1.7))
    client.pump(lambda: len(client.received(named)) == 1, 5.0)
    client.pump(lambda: len(client.received(state)) == 2, 5.0)
    assert client.received(state)[0] == (ns(1.6), raw)  # the viewer shows what was sent
    assert json.loads(client.received(named)[0][1])["t"] == 1.7
    assert view.refused == {state: 1}


def test_the_server_time_follows_the_newest_clock(served):
    view, client = served
    view.forward(itf.TOPIC_CLOCK, serialize_message(clock_message(1.625)))
    client.pump(lambda: bool(client.times), 5.0)
    assert client.times[-1] == ns(1.625)
    assert view.clock_ns == ns(1.625)


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.20", "::", "10.0.0.1"])
def test_a_host_that_is_not_loopback_is_refused_naming_it(host):
    with pytest.raises(ParameterError, match=rf"parameter host '{host}' is not a loopback "
                                             r"address.*allow_remote:=true"):
        LiveViewSettings(host=host, port=0)
    assert check_bind_host(host, allow_remote=True) == host


@pytest.mark.parametrize(("host", "bound"), [("127.0.0.1", "127.0.0.1"), ("127.0.0.5", "127.0.0.5"),
                                            ("::1", "::1"), ("localhost", "127.0.0.1")])
def test_loopback_hosts_are_taken(host, bound):
    assert check_bind_host(host, allow_remote=False) == bound


@pytest.mark.parametrize(("settings", "message"), [
    ({"host": "example.org"}, r"parameter host must be an IP address .* got 'example.org'"),
    ({"host": ""}, r"parameter host must be an IP address, got ''"),
    ({"port": 65536}, r"parameter port must be an integer in 0..65535 .* got 65536"),
    ({"port": True}, r"parameter port must be an integer .* got True"),
    ({"topics": ()}, r"parameter topics must name at least one topic"),
    ({"topics": ("/clock", "/clock")}, r"parameter topics names a topic twice"),
    ({"topics": ("/lpre/nope",)}, r"parameter topics: unknown topic '/lpre/nope'"),
])
def test_bad_settings_are_refused_with_one_line_naming_the_parameter(settings, message):
    with pytest.raises(ParameterError, match=message) as info:
        LiveViewSettings(**settings)
    assert "\n" not in str(info.value)


def test_a_port_in_use_is_a_parameter_error_naming_the_port():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ParameterError, match=rf"parameter port: cannot serve on "
                                                 rf"127.0.0.1:{port}: .*in use"):
            LiveView(LiveViewSettings(port=port))


def _listening_addresses(port: int) -> set[str]:
    """The local addresses of the IPv4 TCP sockets listening on port (/proc/net/tcp)."""
    found = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        address, local_port = local.split(":")
        if state == "0A" and int(local_port, 16) == port:  # 0A: TCP_LISTEN
            found.add(socket.inet_ntoa(bytes.fromhex(address)[::-1]))
    return found


def test_the_server_listens_on_loopback_only():
    view = _view()
    try:
        with socket.create_connection(("127.0.0.1", view.port), timeout=2):
            pass
        assert _listening_addresses(view.port) == {"127.0.0.1"}
    finally:
        view.close()


# --- the node, against a publisher process and the recorder ----------------------------


def _start_live_view(ros_processes, env, *params: str):
    args = ["-m", "lpre_plant.recording.live_view_node", "--ros-args", "-p", "port:=0"]
    for param in params:
        args += ["-p", param]
    node = ros_processes(args, env, cwd=REPO)
    ready = node.wait_for_event("ready", START_TIMEOUT_S)
    return node, ready


@pytest.mark.ros
@pytest.mark.slow
def test_the_node_serves_what_the_graph_publishes_as_it_was_recorded(tmp_path, ros_env,
                                                                      ros_processes):
    node, ready = _start_live_view(ros_processes, ros_env)
    assert ready["host"] == "127.0.0.1" and ready["topics"] == list(DEFAULT_TOPICS)
    client = FoxgloveClient(str(ready["url"]))
    try:
        client.pump(lambda: len(client.channels) >= 2 * len(DEFAULT_TOPICS) - 1, 10.0)
        assert set(DEFAULT_TOPICS) <= set(client.channels)
        state, named = itf.TOPIC_STATE, named_topic(itf.TOPIC_STATE)
        client.subscribe([state, named, itf.TOPIC_REFERENCE])
        watched = {node.wait_for_event("subscribed", START_TIMEOUT_S)["topic"]
                   for _ in range(2)}
        assert watched == {state, itf.TOPIC_REFERENCE}
        output = tmp_path / "run.mcap"
        recorder = ros_processes([RECORD, "-o", output], ros_env, cwd=REPO)
        recorder.wait_for_event("ready", START_TIMEOUT_S)
        ticks = 400
        # the talker waits for both listeners of /lpre/state (the recorder and the view):
        # on a loaded machine a late participant is found only at its next announcement
        talker = ros_processes([PEER, "pub", "--ticks", str(ticks), "--exit-when-done",
                                "--period-s", "0.001", "--subscribers", "2",
                                "--match", itf.TOPIC_STATE], ros_env)
        talker.wait_for_event("done", START_TIMEOUT_S + ticks * 0.01)
        client.pump_for(2.0)
        assert stop(talker) == 0
        assert stop(recorder) == 0, recorder.transcript()
    finally:
        client.close()
    assert stop(node) == 0, node.transcript()
    closed = node.events("closed")[-1]
    assert closed["forwarded"][state] >= ticks // 2
    recorded = read_vectors(output, [state, itf.TOPIC_REFERENCE])
    by_stamp = {round(t * 1e9): row for t, row in zip(recorded[state].t,
                                                      recorded[state].data, strict=True)}
    got = client.received(state)
    # best effort on loopback loses next to nothing; every one received is as recorded
    assert len(got) >= 0.9 * ticks, f"{len(got)} of {ticks} states reached the client"
    for log_time, data in got:
        t, values = itf.unpack(deserialize_message(data, Float64MultiArray), itf.STATE_NAMES)
        assert log_time == round(t * 1e9)
        np.testing.assert_array_equal(values, by_stamp[log_time])
    named_docs = [json.loads(data) for _, data in client.received(named)]
    assert len(named_docs) == len(got)
    for doc in named_docs:
        np.testing.assert_array_equal([doc[n] for n in itf.STATE_NAMES],
                                      by_stamp[round(doc["t"] * 1e9)])
    (ref_time, ref_data), = client.received(itf.TOPIC_REFERENCE)  # latched: a late viewer
    _, ref = itf.unpack(deserialize_message(ref_data, Float64MultiArray), itf.REFERENCE_NAMES)
    np.testing.assert_array_equal(ref, recorded[itf.TOPIC_REFERENCE].data[-1])


@pytest.mark.ros
@pytest.mark.slow
def test_the_node_without_a_client_subscribes_to_nothing_and_stops_cleanly(ros_env,
                                                                            ros_processes,
                                                                            tmp_path):
    node, _ = _start_live_view(ros_processes, ros_env)
    recorder = ros_processes([RECORD, "-o", tmp_path / "run.mcap"], ros_env, cwd=REPO)
    recorder.wait_for_event("ready", START_TIMEOUT_S)
    talker = ros_processes([PEER, "pub", "--ticks", "200", "--exit-when-done"], ros_env)
    done = talker.wait_for_event("done", START_TIMEOUT_S + 5)
    assert done["sent"][itf.TOPIC_STATE] == 200
    assert stop(talker) == 0 and stop(recorder) == 0
    assert stop(node) == 0, node.transcript()
    assert node.events("subscribed") == []
    assert node.events("closed")[-1]["forwarded"] == {}


@pytest.mark.ros
@pytest.mark.parametrize(("param", "message"), [
    ("host:=0.0.0.0", "parameter host '0.0.0.0' is not a loopback address"),
    ("port:=-1", "parameter port must be an integer in 0..65535"),
])
def test_the_node_refuses_a_bad_parameter_with_one_line_and_exit_2(ros_env, param, message):
    proc = subprocess.run(
        [sys.executable, "-m", "lpre_plant.recording.live_view_node", "--ros-args",
         "-p", param], env=ros_env, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines == [f"lpre_live_view: bad parameter: {lines[0].split(': ', 2)[2]}"]
    assert message in lines[0]
