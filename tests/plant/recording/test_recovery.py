"""lpre_plant.recording.recovery and scripts/bag_recover.py: a file cut as a killed
recorder leaves it is refused unless allowed, read up to the cut, and recovered."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from lpre_plant.errors import RecordingError
from lpre_plant.graph import contract as itf
from lpre_plant.recording.reader import read_info, read_vectors
from lpre_plant.recording.recovery import recover
from lpre_plant.recording.scan import TruncatedRecordingWarning
from lpre_plant.recording.writer import BagWriter
from recording_files import check_layout, check_vector_messages, fill_recording, read_with_rosbags
from recording_peer import expected_counts
from rosproc import HELPERS

RECOVER = HELPERS.parent.parent / "scripts" / "bag_recover.py"


def truncated_copy(tmp_path: Path, ticks: int) -> Path:
    """A file cut as a killed recorder leaves it: flushed chunks, then half a record."""
    cut = tmp_path / "cut.mcap"
    writer = BagWriter(cut, chunk_size=2048)
    fill_recording(writer, ticks, 0.01)
    writer.flush()
    flushed = cut.read_bytes()
    writer.close()
    cut.write_bytes(flushed + b"\x05\x40\x00")  # a message record cut short
    return cut


def test_truncated_file_is_refused_unless_allowed_then_recovered(tmp_path):
    cut = truncated_copy(tmp_path, ticks=40)

    with pytest.raises(RecordingError, match="is truncated .*bag_recover.py"):
        read_vectors(cut)
    with pytest.warns(TruncatedRecordingWarning):
        partial = read_vectors(cut, allow_truncated=True)
    assert len(partial[itf.TOPIC_STATE]) == 40  # everything was flushed before the cut
    assert not read_info(cut).complete

    result = recover(cut, tmp_path / "fixed.mcap")

    assert not result.source_complete
    assert dict(result.summary.counts) == expected_counts(40)
    fixed = tmp_path / "fixed.mcap"
    check_layout(fixed)
    types, messages = read_with_rosbags(fixed)
    assert {t: len(m) for t, m in messages.items()} == expected_counts(40)
    check_vector_messages(messages[itf.TOPIC_STATE], itf.TOPIC_STATE)
    assert read_info(fixed).rosbag2["custom_data"]["recovered_from"] == "cut.mcap"


def test_recover_script(tmp_path):
    cut = truncated_copy(tmp_path, ticks=20)

    result = subprocess.run(
        [sys.executable, str(RECOVER), str(cut)], capture_output=True, text=True, timeout=60
    )

    assert result.returncode == 0, result.stderr
    assert "was cut" in result.stdout and "/lpre/state: 20" in result.stdout
    assert read_info(tmp_path / "cut.recovered.mcap").complete
    again = subprocess.run(
        [sys.executable, str(RECOVER), str(cut)], capture_output=True, text=True, timeout=60
    )
    assert again.returncode == 1 and "refusing to overwrite" in again.stderr

