"""lpre_plant.recording.player_node through scripts/replay.py: the player as a
process on a private ROS domain, replaying a file written without ROS to the
listener of tests/helpers/recording_peer.py (topics, /clock, rate, order,
loop), and refusing a topic not recorded."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lpre_plant.graph import contract as itf
from lpre_plant.recording.writer import BagWriter
from recording_files import (
    ALL_PEER_TOPICS,
    DAMAGES,
    damaged_copy,
    fill_recording,
    ns,
    vector_bytes,
    write_recording,
)
from recording_peer import REFERENCE_T_S, expected_counts, expected_values, hostile_messages
from rosproc import HELPERS, stop

PEER = HELPERS / "recording_peer.py"
REPLAY = HELPERS.parent.parent / "scripts" / "replay.py"
START_TIMEOUT_S = 30.0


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
@pytest.mark.slow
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
@pytest.mark.slow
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
@pytest.mark.slow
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



@pytest.mark.ros
@pytest.mark.slow
def test_player_skips_stamps_outside_the_plausible_span(tmp_path, ros_env, ros_processes):
    """One far-future log time and one far-future stamp: skipped, counted; no wait for years."""
    recording = tmp_path / "future.mcap"
    with BagWriter(recording) as writer:
        fill_recording(writer, 20, 0.01)
        writer.write(itf.TOPIC_STATE, 10**19, vector_bytes(itf.TOPIC_STATE, 1.7))
        writer.write(itf.TOPIC_STATE, ns(1.6), hostile_messages(1.6)["1e10"])
    listener = start_listener(ros_processes, ros_env, [itf.TOPIC_STATE])

    player, _ = replay(ros_processes, ros_env, recording, "--topics", itf.TOPIC_STATE,
                       "--rate", "1")

    assert player.events("ready")[0]["skipped"] == 2
    assert [m["t"] for m in received(listener)[itf.TOPIC_STATE]] == pytest.approx(
        [1.5 + 0.01 * k for k in range(20)])


@pytest.mark.ros
@pytest.mark.slow
def test_player_refuses_damaged_files_with_one_line(tmp_path, ros_env):
    intact = write_recording(tmp_path / "run.mcap", ticks=200, chunk_size=2048)
    for name in DAMAGES:
        path = damaged_copy(intact, name, tmp_path)
        result = subprocess.run(
            [sys.executable, str(REPLAY), str(path), "--linger-s", "0"],
            env=ros_env, capture_output=True, text=True, timeout=60,
        )
        assert result.returncode == 1, (name, result.stderr)
        assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr, result.stderr
