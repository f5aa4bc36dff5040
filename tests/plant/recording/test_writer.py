"""lpre_plant.recording.writer: the rosbag2 layout of what `BagWriter` writes, read
back by rosbags and by the mcap library, and the writer's refusals."""

from __future__ import annotations

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from lpre_plant.errors import RecordingError
from lpre_plant.graph import contract as itf
from lpre_plant.recording.layout import VECTOR_TYPE, msgtype_for
from lpre_plant.recording.reader import read_info
from lpre_plant.recording.writer import BagWriter
from recording_files import (
    ALL_PEER_TOPICS,
    check_layout,
    check_vector_messages,
    ns,
    read_with_rosbags,
    write_recording,
)
from recording_peer import REFERENCE_T_S, STREAM_TOPICS, expected_counts


def test_written_file_has_the_rosbag2_layout(tmp_path):
    path = write_recording(tmp_path / "run.mcap", ticks=50)

    check_layout(path)
    info = read_info(path)
    assert info.complete and info.profile == "ros2"
    assert info.message_count == sum(expected_counts(50).values())
    assert {t: c.message_count for t, c in info.channels.items()} == expected_counts(50)
    assert info.channels[itf.TOPIC_REFERENCE].offered_qos[0].durability == "transient_local"
    assert info.rosbag2["ros_distro"] == "jazzy"
    assert info.start_ns == ns(REFERENCE_T_S) and info.end_ns == ns(1.5 + 49 * 0.01)


def test_rosbags_reads_what_bag_wrote(tmp_path):
    path = write_recording(tmp_path / "run.mcap", ticks=30)

    types, messages = read_with_rosbags(path)

    assert types == {t: msgtype_for(t) for t in ALL_PEER_TOPICS}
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
        BagWriter(tmp_path / name, **options)
    assert (tmp_path / "exists.mcap").read_bytes() == b"keep me"


def test_writer_refuses_unknown_topic_and_use_after_close(tmp_path):
    writer = BagWriter(tmp_path / "run.mcap")
    with pytest.raises(RecordingError, match="write on /lpre/state before add_topic"):
        writer.write(itf.TOPIC_STATE, 0, b"")
    summary = writer.close()
    assert writer.close() is summary and summary.message_count == 0
    with pytest.raises(RecordingError, match="is closed"):
        writer.add_topic(itf.TOPIC_STATE, VECTOR_TYPE)
    assert read_info(tmp_path / "run.mcap").complete

