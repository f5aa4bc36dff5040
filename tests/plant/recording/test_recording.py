"""Recording and replay: the MCAP layout, lpre_plant.recording.bag, the recorder and the player.

The layout is checked with two readers that share no code with the writer:
rosbags (the rosbag2 reader the report also can use) and the mcap library's
summary. The ``ros`` tests start the recorder, the player and the peers of
tests/helpers/recording_peer.py as processes on a private ROS domain.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys.msg import get_types_from_msg
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from lpre_plant.errors import MessageError, RecordingError
from lpre_plant.graph import contract as itf
from lpre_plant.recording import bag
from recording_peer import (
    REFERENCE_T_S,
    STREAM_TOPICS,
    clock_message,
    expected_counts,
    expected_values,
    tick_time,
)
from rosproc import HELPERS, stop

REPO = HELPERS.parent.parent
PEER = HELPERS / "recording_peer.py"
RECORD = REPO / "scripts" / "record.py"
REPLAY = REPO / "scripts" / "replay.py"
RECOVER = REPO / "scripts" / "bag_recover.py"
START_TIMEOUT_S = 30.0
SEPARATOR = "\n" + "=" * 80 + "\n"
ALL_PEER_TOPICS = (itf.TOPIC_CLOCK, itf.TOPIC_REFERENCE, *STREAM_TOPICS)


def ns(t: float) -> int:
    return round(t * 1e9)


def vector_bytes(topic: str, t: float) -> bytes:
    names = itf.VECTOR_TOPICS[topic].names
    return serialize_message(itf.pack(t, expected_values(topic, t), names))


def write_recording(path: Path, ticks: int, tick_s: float = 0.01, **writer_options) -> Path:
    """A recording as the peer publisher would produce it, written without ROS."""
    with bag.BagWriter(path, **writer_options) as writer:
        fill_recording(writer, ticks, tick_s)
    return path


def fill_recording(writer: bag.BagWriter, ticks: int, tick_s: float) -> None:
    for topic in ALL_PEER_TOPICS:
        spec = bag.OfferedQos.from_spec(itf.qos_for(topic))
        writer.add_topic(topic, bag.msgtype_for(topic), [spec])
    writer.write(itf.TOPIC_REFERENCE, ns(REFERENCE_T_S), vector_bytes(itf.TOPIC_REFERENCE, 1.25))
    for k in range(ticks):
        t = 1.5 + k * tick_s
        writer.write(itf.TOPIC_CLOCK, ns(t), serialize_message(clock_message(t)))
        for topic in (itf.TOPIC_STATE, itf.TOPIC_OUTPUTS):
            writer.write(topic, ns(t), vector_bytes(topic, t))
        if k % 10 == 0:
            writer.write(itf.TOPIC_SECTIONS_CMD, ns(t), vector_bytes(itf.TOPIC_SECTIONS_CMD, t))


def read_with_rosbags(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, object]]]]:
    """(topic -> type, topic -> [(log time, message)]) by the rosbags reader."""
    messages: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([path]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            messages.setdefault(connection.topic, []).append((timestamp, msg))
    return types, messages


def check_vector_messages(messages: list[tuple[int, object]], topic: str) -> None:
    """Every message holds the peer's values and is logged at its data[0]."""
    label = itf.VECTOR_TOPICS[topic].label
    for log_time, msg in messages:
        data = np.asarray(msg.data)
        assert msg.layout.dim[0].label == label
        assert log_time == ns(data[0])
        np.testing.assert_array_equal(data[1:], expected_values(topic, data[0]))


def check_layout(path: Path) -> None:
    """Profile, encodings, channel metadata, indexes, statistics, rosbag2 metadata."""
    with path.open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        schemas = {s.name: s for s in summary.schemas.values()}
        assert {s.encoding for s in schemas.values()} == {"ros2msg"}
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            msgtype = summary.schemas[channel.schema_id].name
            assert channel.metadata["topic_type_hash"] == bag.type_hash(msgtype)
            assert yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert summary.chunk_indexes
        assert all(index.message_index_offsets for index in summary.chunk_indexes)
        assert [m.name for m in summary.metadata_indexes] == ["rosbag2"]
        (metadata,) = list(reader.iter_metadata())
        info = yaml.safe_load(metadata.metadata["serialized_metadata"])
    stats = summary.statistics
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["message_count"] == stats.message_count
    assert info["starting_time"]["nanoseconds_since_epoch"] == stats.message_start_time
    assert info["duration"]["nanoseconds"] == stats.message_end_time - stats.message_start_time
    by_topic = {e["topic_metadata"]["name"]: e for e in info["topics_with_message_count"]}
    for channel_id, channel in summary.channels.items():
        entry = by_topic[channel.topic]
        assert entry["message_count"] == stats.channel_message_counts.get(channel_id, 0)
        assert entry["topic_metadata"]["type"] == summary.schemas[channel.schema_id].name


# --- message definitions, hashes, QoS ----------------------------------------------


def test_schema_text_is_the_installed_msg_files_with_rosbag2_separators():
    text = bag.message_definition(bag.VECTOR_TYPE)
    own = bag._interface_file("std_msgs", "msg", "Float64MultiArray", ".msg").read_text()
    layout = bag._interface_file("std_msgs", "msg", "MultiArrayLayout", ".msg").read_text()
    dim = bag._interface_file("std_msgs", "msg", "MultiArrayDimension", ".msg").read_text()

    assert text == (
        own
        + SEPARATOR
        + "MSG: std_msgs/MultiArrayLayout\n"
        + layout
        + SEPARATOR
        + "MSG: std_msgs/MultiArrayDimension\n"
        + dim
    )
    clock = bag.message_definition(bag.CLOCK_TYPE)
    assert SEPARATOR + "MSG: builtin_interfaces/Time\n" in clock
    assert "int32 sec" in clock and "uint32 nanosec" in clock


@pytest.mark.parametrize("msgtype", [bag.VECTOR_TYPE, bag.CLOCK_TYPE])
def test_rosbags_parses_the_schema_text(msgtype):
    types = get_types_from_msg(bag.message_definition(msgtype), msgtype)

    assert msgtype in types
    if msgtype == bag.VECTOR_TYPE:
        assert {"std_msgs/msg/MultiArrayLayout", "std_msgs/msg/MultiArrayDimension"} <= set(types)


def test_type_hash_is_rihs01():
    assert bag.type_hash(bag.VECTOR_TYPE) != bag.type_hash(bag.CLOCK_TYPE)
    for msgtype in (bag.VECTOR_TYPE, bag.CLOCK_TYPE):
        prefix, digest = bag.type_hash(msgtype).split("_")
        assert prefix == "RIHS01" and len(digest) == 64 and int(digest, 16) >= 0


def test_unknown_message_type_is_a_clear_error():
    with pytest.raises(RecordingError, match=r"no \.msg file for std_msgs/msg/NoSuchType"):
        bag.message_definition("std_msgs/msg/NoSuchType")
    with pytest.raises(RecordingError, match="is not 'package/Type'"):
        bag.message_definition("Float64MultiArray")


def test_offered_qos_round_trips_and_reads_rosbag2_integers():
    latched = bag.OfferedQos.from_spec(itf.LATCHED_QOS)
    text = yaml.safe_dump([latched.to_dict()], sort_keys=False)

    assert bag.parse_offered_qos(text) == (latched,)
    assert latched.durability == "transient_local" and latched.depth == 1
    old = {**latched.to_dict(), "history": 1, "reliability": 1, "durability": 1, "liveliness": 1}
    assert bag.OfferedQos.from_dict(old) == latched
    assert bag.parse_offered_qos("") == ()
    with pytest.raises(RecordingError, match="QoS durability must be one of"):
        bag.OfferedQos(durability="latched")
    with pytest.raises(RecordingError, match="must be a YAML list"):
        bag.parse_offered_qos("history: keep_last")


# --- CDR decoding -------------------------------------------------------------------


@pytest.mark.parametrize("topic", list(itf.VECTOR_TOPICS))
def test_decode_vector_matches_rclpy_serialization(topic):
    t = 1.5 + 1 / 3
    label, data = bag.decode_vector(vector_bytes(topic, t))

    assert label == itf.VECTOR_TOPICS[topic].label
    assert data[0] == t
    np.testing.assert_array_equal(data[1:], expected_values(topic, t))
    assert bag.message_time_ns(bag.VECTOR_TYPE, vector_bytes(topic, t)) == ns(t)


def test_decode_clock_and_time_of_messages_without_a_time():
    raw = serialize_message(clock_message(2.000123))
    assert bag.decode_clock_ns(raw) == 2_000_123_000
    assert bag.message_time_ns(bag.CLOCK_TYPE, raw) == 2_000_123_000

    empty = serialize_message(Float64MultiArray())
    assert bag.decode_vector(empty)[0] == "" and bag.decode_vector(empty)[1].size == 0
    assert bag.message_time_ns(bag.VECTOR_TYPE, empty) is None
    nan = Float64MultiArray(data=[float("nan"), 1.0])
    nan.layout.dim = [MultiArrayDimension(label="t,x", size=2, stride=2)]
    assert bag.message_time_ns(bag.VECTOR_TYPE, serialize_message(nan)) is None
    negative = serialize_message(itf.pack(-1.0, [0.0], ["x"]))
    assert bag.message_time_ns(bag.VECTOR_TYPE, negative) is None


BAD_CDR = [
    (b"\x00\x01", "too short for a CDR message"),
    (b"\x00\x07\x00\x00" + bytes(8), "unsupported CDR encapsulation 0007"),
    (vector_bytes(itf.TOPIC_STATE, 1.5)[:-8], "message ends at byte"),
]


@pytest.mark.parametrize(("raw", "match"), BAD_CDR, ids=["short", "xcdr2", "truncated"])
def test_decode_vector_rejects_bad_bytes(raw, match):
    with pytest.raises(MessageError, match=match):
        bag.decode_vector(raw)


# --- writing and reading without ROS ------------------------------------------------


def test_written_file_has_the_rosbag2_layout(tmp_path):
    path = write_recording(tmp_path / "run.mcap", ticks=50)

    check_layout(path)
    info = bag.read_info(path)
    assert info.complete and info.profile == "ros2"
    assert info.message_count == sum(expected_counts(50).values())
    assert {t: c.message_count for t, c in info.channels.items()} == expected_counts(50)
    assert info.channels[itf.TOPIC_REFERENCE].offered_qos[0].durability == "transient_local"
    assert info.rosbag2["ros_distro"] == "jazzy"
    assert info.start_ns == ns(REFERENCE_T_S) and info.end_ns == ns(1.5 + 49 * 0.01)


def test_rosbags_reads_what_bag_wrote(tmp_path):
    path = write_recording(tmp_path / "run.mcap", ticks=30)

    types, messages = read_with_rosbags(path)

    assert types == {t: bag.msgtype_for(t) for t in ALL_PEER_TOPICS}
    assert {t: len(m) for t, m in messages.items()} == expected_counts(30)
    for topic in (itf.TOPIC_REFERENCE, *STREAM_TOPICS):
        check_vector_messages(messages[topic], topic)
    for log_time, msg in messages[itf.TOPIC_CLOCK]:
        assert log_time == msg.clock.sec * 1_000_000_000 + msg.clock.nanosec


def test_mcap_ros2_decoder_reads_what_bag_wrote(tmp_path):
    """The schema texts also decode with mcap_ros2's own ros2msg parser."""
    path = write_recording(tmp_path / "run.mcap", ticks=3)

    with path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded = [(c.topic, m.log_time, d) for _, c, m, d in reader.iter_decoded_messages()]

    assert len(decoded) == sum(expected_counts(3).values())
    for topic, log_time, msg in decoded:
        if topic == itf.TOPIC_CLOCK:
            assert log_time == msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        else:
            assert msg.layout.dim[0].label == itf.VECTOR_TOPICS[topic].label
            assert log_time == ns(msg.data[0])


def test_read_vectors_gives_arrays_per_topic_in_log_time_order(tmp_path):
    path = tmp_path / "run.mcap"
    with bag.BagWriter(path) as writer:
        writer.add_topic(itf.TOPIC_STATE, bag.VECTOR_TYPE)
        writer.add_topic(itf.TOPIC_SETPOINT, bag.VECTOR_TYPE)  # recorded, but no message
        for t in (1.502, 1.5, 1.501):  # arrival order is not time order
            writer.write(itf.TOPIC_STATE, ns(t), vector_bytes(itf.TOPIC_STATE, t))

    series = bag.read_vectors(path)

    assert set(series) == {itf.TOPIC_STATE, itf.TOPIC_SETPOINT}
    state = series[itf.TOPIC_STATE]
    assert state.names == itf.STATE_NAMES and len(state) == 3
    np.testing.assert_array_equal(state.t, [1.5, 1.501, 1.502])
    np.testing.assert_allclose(state.t_log, state.t, rtol=0, atol=1e-12)
    assert state.data.shape == (3, 12)
    p_cc = itf.STATE_NAMES.index("p_CC")
    np.testing.assert_array_equal(
        state.column("p_CC"), [expected_values(itf.TOPIC_STATE, t)[p_cc] for t in state.t]
    )
    np.testing.assert_array_equal(state.data[1], expected_values(itf.TOPIC_STATE, 1.501))
    setpoint = series[itf.TOPIC_SETPOINT]
    assert setpoint.names == itf.SETPOINT_NAMES and setpoint.data.shape == (0, 4)
    with pytest.raises(KeyError, match="has no element 'p_XX'"):
        state.column("p_XX")


def test_read_clock(tmp_path):
    clock = bag.read_clock(write_recording(tmp_path / "run.mcap", ticks=5))

    np.testing.assert_allclose(clock.t, 1.5 + 0.01 * np.arange(5), atol=1e-12)
    np.testing.assert_array_equal(clock.t_log, clock.t)


def test_read_vectors_refuses_missing_wrong_and_mislabelled_topics(tmp_path):
    path = write_recording(tmp_path / "run.mcap", ticks=3)
    with pytest.raises(RecordingError, match="has no topic /lpre/valve_angles; it holds"):
        bag.read_vectors(path, [itf.TOPIC_STATE, itf.TOPIC_ANGLES])
    with pytest.raises(RecordingError, match="not std_msgs/msg/Float64MultiArray topics"):
        bag.read_vectors(path, [itf.TOPIC_CLOCK])

    odd = tmp_path / "odd.mcap"
    with bag.BagWriter(odd) as writer:
        writer.add_topic(itf.TOPIC_ANGLES, bag.VECTOR_TYPE)
        # valve sections on the angle topic: labels A_... instead of alpha_...
        writer.write(itf.TOPIC_ANGLES, ns(1.5), vector_bytes(itf.TOPIC_SECTIONS_CMD, 1.5))
    with pytest.raises(RecordingError, match="differ from the contract"):
        bag.read_vectors(odd)
    assert bag.read_vectors(odd, check_contract=False)[itf.TOPIC_ANGLES].names == itf.SECTION_NAMES


WRITER_MISUSE = [
    ("run.txt", {}, "must end in .mcap"),
    ("exists.mcap", {}, "exists; refusing to overwrite"),
    ("run.mcap", {"chunk_size": 0}, "chunk size must be a positive"),
]


@pytest.mark.parametrize(
    ("name", "options", "match"), WRITER_MISUSE, ids=["suffix", "exists", "chunk"]
)
def test_writer_refuses_bad_output(tmp_path, name, options, match):
    (tmp_path / "exists.mcap").write_bytes(b"keep me")
    with pytest.raises(RecordingError, match=match):
        bag.BagWriter(tmp_path / name, **options)
    assert (tmp_path / "exists.mcap").read_bytes() == b"keep me"


def test_writer_refuses_unknown_topic_and_use_after_close(tmp_path):
    writer = bag.BagWriter(tmp_path / "run.mcap")
    with pytest.raises(RecordingError, match="write on /lpre/state before add_topic"):
        writer.write(itf.TOPIC_STATE, 0, b"")
    summary = writer.close()
    assert writer.close() is summary and summary.message_count == 0
    with pytest.raises(RecordingError, match="is closed"):
        writer.add_topic(itf.TOPIC_STATE, bag.VECTOR_TYPE)
    assert bag.read_info(tmp_path / "run.mcap").complete


# --- truncated files and recovery ----------------------------------------------------


def truncated_copy(tmp_path: Path, ticks: int) -> Path:
    """A file cut as a killed recorder leaves it: flushed chunks, then half a record."""
    cut = tmp_path / "cut.mcap"
    writer = bag.BagWriter(cut, chunk_size=2048)
    fill_recording(writer, ticks, 0.01)
    writer.flush()
    flushed = cut.read_bytes()
    writer.close()
    cut.write_bytes(flushed + b"\x05\x40\x00")  # a message record cut short
    return cut


def test_truncated_file_is_refused_unless_allowed_then_recovered(tmp_path):
    cut = truncated_copy(tmp_path, ticks=40)

    with pytest.raises(RecordingError, match="is truncated .*bag_recover.py"):
        bag.read_vectors(cut)
    with pytest.warns(bag.TruncatedRecordingWarning):
        partial = bag.read_vectors(cut, allow_truncated=True)
    assert len(partial[itf.TOPIC_STATE]) == 40  # everything was flushed before the cut
    assert not bag.read_info(cut).complete

    result = bag.recover(cut, tmp_path / "fixed.mcap")

    assert not result.source_complete
    assert dict(result.summary.counts) == expected_counts(40)
    fixed = tmp_path / "fixed.mcap"
    check_layout(fixed)
    types, messages = read_with_rosbags(fixed)
    assert {t: len(m) for t, m in messages.items()} == expected_counts(40)
    check_vector_messages(messages[itf.TOPIC_STATE], itf.TOPIC_STATE)
    assert bag.read_info(fixed).rosbag2["custom_data"]["recovered_from"] == "cut.mcap"


def test_recover_script(tmp_path):
    cut = truncated_copy(tmp_path, ticks=20)

    result = subprocess.run(
        [sys.executable, str(RECOVER), str(cut)], capture_output=True, text=True, timeout=60
    )

    assert result.returncode == 0, result.stderr
    assert "was cut" in result.stdout and "/lpre/state: 20" in result.stdout
    assert bag.read_info(tmp_path / "cut.recovered.mcap").complete
    again = subprocess.run(
        [sys.executable, str(RECOVER), str(cut)], capture_output=True, text=True, timeout=60
    )
    assert again.returncode == 1 and "refusing to overwrite" in again.stderr


def test_not_an_mcap_file_is_a_clear_error(tmp_path):
    path = tmp_path / "notes.mcap"
    path.write_text("not a recording")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        bag.read_info(path)


# --- the recorder and the player as processes ----------------------------------------


def start_recorder(ros_processes, env, output: Path, *extra: str):
    recorder = ros_processes([RECORD, "-o", output, *extra], env, cwd=REPO)
    recorder.wait_for_event("ready", START_TIMEOUT_S)
    return recorder


def publish(ros_processes, env, ticks: int, *extra: str) -> dict[str, int]:
    talker = ros_processes([PEER, "pub", "--ticks", str(ticks), "--exit-when-done", *extra], env)
    done = talker.wait_for_event("done", START_TIMEOUT_S + ticks * 0.01)
    assert stop(talker) == 0, talker.transcript()
    return done["sent"]


@pytest.mark.ros
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_recorder_records_every_message_and_finalises(tmp_path, ros_env, ros_processes, sig):
    ticks = 300
    output = tmp_path / "run.mcap"
    recorder = start_recorder(ros_processes, ros_env, output)

    sent = publish(ros_processes, ros_env, ticks)
    recorder.popen.send_signal(sig)
    closed = recorder.wait_for_event("closed", 15.0)

    assert recorder.popen.wait(timeout=10.0) == 0, recorder.transcript()
    assert sent == expected_counts(ticks)
    assert closed["counts"] == sent and closed["time_fallbacks"] == 0
    check_layout(output)
    types, messages = read_with_rosbags(output)
    assert types == {t: bag.msgtype_for(t) for t in sent}
    assert {t: len(m) for t, m in messages.items()} == sent
    for topic in (itf.TOPIC_REFERENCE, *STREAM_TOPICS):
        check_vector_messages(messages[topic], topic)
    clock = [(log, m.clock.sec + 1e-9 * m.clock.nanosec) for log, m in messages[itf.TOPIC_CLOCK]]
    assert [log for log, _ in clock] == [ns(t) for _, t in clock]
    np.testing.assert_allclose(sorted(t for _, t in clock), [tick_time(k) for k in range(ticks)])
    info = bag.read_info(output)
    assert info.channels[itf.TOPIC_REFERENCE].offered_qos[0].durability == "transient_local"
    assert info.channels[itf.TOPIC_STATE].offered_qos[0].reliability == "reliable"


@pytest.mark.ros
def test_killed_recorder_leaves_a_readable_file_and_params_file_applies(
    tmp_path, ros_env, ros_processes
):
    params = tmp_path / "rec.yaml"
    topics = [itf.TOPIC_CLOCK, itf.TOPIC_STATE, itf.TOPIC_SECTIONS_CMD]
    params.write_text(
        yaml.safe_dump(
            {
                "lpre_recorder": {
                    "ros__parameters": {
                        "topics": topics,
                        "flush_period_s": 0.2,
                        "chunk_size": 4096,
                    }
                }
            }
        )
    )
    output = tmp_path / "killed.mcap"
    recorder = start_recorder(ros_processes, ros_env, output, "--params-file", params)
    assert recorder.events("ready")[0]["topics"] == topics

    sent = publish(ros_processes, ros_env, 200, "--match", *topics)
    time.sleep(0.8)  # more than flush_period_s: everything received is on disk
    recorder.popen.send_signal(signal.SIGKILL)
    assert stop(recorder) == -signal.SIGKILL

    with pytest.raises(RecordingError, match="is truncated"):
        bag.read_vectors(output)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", bag.TruncatedRecordingWarning)
        partial = bag.read_vectors(output, allow_truncated=True)
    assert set(partial) == {itf.TOPIC_STATE, itf.TOPIC_SECTIONS_CMD}
    assert len(partial[itf.TOPIC_STATE]) == sent[itf.TOPIC_STATE]

    fixed = tmp_path / "fixed.mcap"
    result = subprocess.run(
        [sys.executable, str(RECOVER), str(output), str(fixed)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    check_layout(fixed)
    _, messages = read_with_rosbags(fixed)
    assert {t: len(m) for t, m in messages.items()} == {t: sent[t] for t in topics}


RECORDER_MISUSE = [
    (["--topics", "/lpre/nonsense"], "unknown topic '/lpre/nonsense'"),
    (["--chunk-size", "10"], "chunk_size must be >= 1024"),
    (["--flush-period-s", "-1"], "flush_period_s must be >= 0"),
]


@pytest.mark.ros
@pytest.mark.parametrize(("args", "match"), RECORDER_MISUSE, ids=["topic", "chunk", "flush"])
def test_recorder_refuses_bad_parameters(tmp_path, ros_env, args, match):
    result = subprocess.run(
        [sys.executable, str(RECORD), "-o", str(tmp_path / "x.mcap"), *args],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 1
    assert match in result.stderr


@pytest.mark.ros
def test_recorder_refuses_to_overwrite(tmp_path, ros_env):
    output = tmp_path / "x.mcap"
    output.write_bytes(b"old")
    result = subprocess.run(
        [sys.executable, str(RECORD), "-o", str(output)],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 1 and "refusing to overwrite" in result.stderr
    assert output.read_bytes() == b"old"


def start_listener(ros_processes, env, topics):
    listener = ros_processes([PEER, "sub", "--topics", *topics], env)
    listener.wait_for_event("ready", START_TIMEOUT_S)
    return listener


def replay(ros_processes, env, recording: Path, *args: str):
    player = ros_processes([REPLAY, recording, "--wait-for-subscribers", "1", *args], env)
    done = player.wait_for_event("done", START_TIMEOUT_S)
    player.popen.wait(timeout=START_TIMEOUT_S)  # it ends by itself after "done"
    assert stop(player) == 0, player.transcript()
    return player, done


def received(listener) -> dict[str, list[dict]]:
    stop(listener)
    out: dict[str, list[dict]] = {}
    for msg in listener.events("msg"):
        out.setdefault(msg["topic"], []).append(msg)
    return out


@pytest.mark.ros
def test_player_replays_chosen_topics_with_clock_at_the_rate(tmp_path, ros_env, ros_processes):
    recording = write_recording(tmp_path / "run.mcap", ticks=101, tick_s=0.01)  # 1 s of sim time
    topics = [itf.TOPIC_STATE, itf.TOPIC_REFERENCE]
    listener = start_listener(ros_processes, ros_env, [*topics, itf.TOPIC_CLOCK, itf.TOPIC_OUTPUTS])

    player, _ = replay(
        ros_processes, ros_env, recording, "--topics", *topics, "--clock", "--rate", "2"
    )

    got = received(listener)
    assert set(got) == {itf.TOPIC_STATE, itf.TOPIC_REFERENCE, itf.TOPIC_CLOCK}  # no outputs
    state = got[itf.TOPIC_STATE]
    assert [m["t"] for m in state] == pytest.approx([1.5 + 0.01 * k for k in range(101)])
    for m in state:
        np.testing.assert_array_equal(m["values"], expected_values(itf.TOPIC_STATE, m["t"]))
    assert [m["t"] for m in got[itf.TOPIC_REFERENCE]] == [REFERENCE_T_S]
    clock = [m["t"] for m in got[itf.TOPIC_CLOCK]]
    assert clock == pytest.approx([REFERENCE_T_S, *(1.5 + 0.01 * k for k in range(101))])
    (done,) = player.events("pass_done")
    assert done["published"] == {itf.TOPIC_STATE: 101, itf.TOPIC_REFERENCE: 1}
    # 1 s of simulation time at rate 2: half a second of wall time between first and last
    wall = state[-1]["wall"] - state[0]["wall"]
    assert 0.4 < wall < 0.7, wall


@pytest.mark.ros
def test_player_as_fast_as_possible_replays_all_topics_in_order(tmp_path, ros_env, ros_processes):
    ticks = 400
    recording = write_recording(tmp_path / "run.mcap", ticks=ticks, tick_s=0.01)  # 4 s of sim
    listener = start_listener(ros_processes, ros_env, ALL_PEER_TOPICS)

    player, _ = replay(ros_processes, ros_env, recording, "--as-fast-as-possible")

    got = received(listener)
    assert {t: len(m) for t, m in got.items()} == expected_counts(ticks)
    for topic, msgs in got.items():
        times = [m["t"] for m in msgs]
        assert times == sorted(times), topic
    (done,) = player.events("pass_done")
    assert done["clock"] == 0  # the recorded /clock was replayed as a topic
    assert done["wall_s"] < 2.0  # unpaced: well under the 4 s of simulation time


@pytest.mark.ros
def test_player_loops_until_stopped(tmp_path, ros_env, ros_processes):
    recording = write_recording(tmp_path / "run.mcap", ticks=20, tick_s=0.01)
    listener = start_listener(ros_processes, ros_env, [itf.TOPIC_STATE])
    player = ros_processes(
        [REPLAY, recording, "--topics", itf.TOPIC_STATE, "--loop", "--rate", "4",
         "--wait-for-subscribers", "1"],
        ros_env,
    )  # fmt: skip
    player.wait_for_line(lambda line: '"index": 3' in line, START_TIMEOUT_S)

    assert stop(player) == 0
    assert len(player.events("done")) == 1
    state = [m["t"] for m in received(listener)[itf.TOPIC_STATE]]
    assert len(state) >= 60
    assert state[:40] == pytest.approx([1.5 + 0.01 * (k % 20) for k in range(40)])


@pytest.mark.ros
def test_player_refuses_a_topic_not_recorded(tmp_path, ros_env):
    recording = write_recording(tmp_path / "run.mcap", ticks=2)
    result = subprocess.run(
        [sys.executable, str(REPLAY), str(recording), "--topics", itf.TOPIC_ANGLES],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 1
    assert "has no topic /lpre/valve_angles; it holds: /clock" in result.stderr
