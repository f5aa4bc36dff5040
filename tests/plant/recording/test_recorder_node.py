"""lpre_plant.recording.recorder_node through scripts/record.py: the recorder as a
process on a private ROS domain, recording what tests/helpers/recording_peer.py
publishes, finalising on SIGINT/SIGTERM, leaving a readable file when killed,
and refusing bad parameters."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from lpre_plant.errors import RecordingError
from lpre_plant.graph import contract as itf
from lpre_plant.recording.layout import msgtype_for
from lpre_plant.recording.reader import read_info, read_vectors
from lpre_plant.recording.scan import TruncatedRecordingWarning
from recording_files import check_layout, check_vector_messages, ns, read_with_rosbags
from recording_peer import (
    HOSTILE_FALLBACK,
    STREAM_TOPICS,
    expected_counts,
    hostile_messages,
    tick_time,
)
from rosproc import HELPERS, stop

REPO = HELPERS.parent.parent
PEER = HELPERS / "recording_peer.py"
RECORD = REPO / "scripts" / "record.py"
RECOVER = REPO / "scripts" / "bag_recover.py"
START_TIMEOUT_S = 30.0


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
@pytest.mark.slow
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
    assert types == {t: msgtype_for(t) for t in sent}
    assert {t: len(m) for t, m in messages.items()} == sent
    for topic in (itf.TOPIC_REFERENCE, *STREAM_TOPICS):
        check_vector_messages(messages[topic], topic)
    clock = [(log, m.clock.sec + 1e-9 * m.clock.nanosec) for log, m in messages[itf.TOPIC_CLOCK]]
    assert [log for log, _ in clock] == [ns(t) for _, t in clock]
    np.testing.assert_allclose(sorted(t for _, t in clock), [tick_time(k) for k in range(ticks)])
    info = read_info(output)
    assert info.channels[itf.TOPIC_REFERENCE].offered_qos[0].durability == "transient_local"
    assert info.channels[itf.TOPIC_STATE].offered_qos[0].reliability == "reliable"


@pytest.mark.ros
@pytest.mark.slow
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
        read_vectors(output)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedRecordingWarning)
        partial = read_vectors(output, allow_truncated=True)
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
    assert result.returncode == 2  # a bad parameter, as in every node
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



@pytest.mark.ros
@pytest.mark.slow
def test_recorder_records_hostile_messages_and_keeps_recording(tmp_path, ros_env, ros_processes):
    """1e300, 1e10, NaN, inf and negative stamps, a non-UTF-8 label, two dims, wrong sizes
    and labels on /lpre/state: all recorded (no usable stamp: at the receive time,
    counted per cause), and every clean message after them too."""
    ticks = 100
    output = tmp_path / "hostile.mcap"
    recorder = start_recorder(ros_processes, ros_env, output)

    sent = publish(ros_processes, ros_env, ticks, "--hostile")
    recorder.popen.send_signal(signal.SIGINT)
    closed = recorder.wait_for_event("closed", 15.0)

    assert recorder.popen.wait(timeout=10.0) == 0, recorder.transcript()
    hostile = len(hostile_messages(1.5))
    assert sent[itf.TOPIC_STATE] == ticks + hostile
    assert closed["counts"] == sent  # every message recorded
    expected: dict[str, int] = {}
    for cause in HOSTILE_FALLBACK.values():
        expected[cause] = expected.get(cause, 0) + 1
    assert closed["fallbacks"] == {itf.TOPIC_STATE: expected}
    assert closed["time_fallbacks"] == sum(expected.values())
    info = read_info(output)
    assert info.complete
    assert json.loads(info.metadata["lpre_recorder"]["log_time_fallbacks"]) == closed["fallbacks"]
    assert info.end_ns <= ns(tick_time(ticks - 1))  # fallbacks logged at a receive time
    state = read_vectors(output)[itf.TOPIC_STATE]
    np.testing.assert_allclose(state.t, [tick_time(k) for k in range(ticks)])
    assert sum(state.skipped.values()) == hostile
    assert "logged at their receive time: /lpre/state:" in recorder.transcript()
