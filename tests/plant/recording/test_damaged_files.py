"""Damaged recordings (flipped bytes in the header, a record length and a chunk, a cut
file, an empty file, a text file) through the scan, the report (evaluation.report and
scripts/report.py) and recovery (recover, scripts/bag_recover.py): one line and a
documented exit status, or a partial result; never a traceback or a MemoryError.
The replay of the same files is in test_player_node.py."""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path

import pytest

from lpre_plant.errors import RecordingError
from lpre_plant.graph import contract as itf
from lpre_plant.recording.reader import read_info, read_vectors
from lpre_plant.recording.recovery import recover
from lpre_plant.recording.scan import TruncatedRecordingWarning
from recording_files import DAMAGES, check_layout, damaged_copy, write_recording
from recording_peer import expected_counts
from rosproc import HELPERS

SCRIPTS = HELPERS.parent.parent / "scripts"
TICKS = 200
#: Which damages leave readable messages (the rest leave none).
READABLE = {"magic", "header", "record-length", "chunk", "cut"}


def _script(name: str):
    spec = importlib.util.spec_from_file_location(f"script_{name}", SCRIPTS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def intact(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("intact")
    return write_recording(folder / "run.mcap", ticks=TICKS, chunk_size=2048)


@pytest.mark.parametrize("name", list(DAMAGES))
def test_strict_readers_refuse_a_damaged_file_with_one_error(intact, tmp_path, name):
    path = damaged_copy(intact, name, tmp_path)
    with pytest.raises(RecordingError) as info:
        read_vectors(path)
    assert "\n" not in str(info.value)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("name", sorted(READABLE))
def test_lenient_reader_keeps_every_readable_chunk(intact, tmp_path, name):
    path = damaged_copy(intact, name, tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TruncatedRecordingWarning)
        state = read_vectors(path, allow_truncated=True).get(itf.TOPIC_STATE)
    assert state is not None and 0 < len(state) <= TICKS
    if name in ("magic", "header"):
        assert len(state) == TICKS  # only the file's first bytes were hit
    if name in ("record-length", "chunk"):
        assert len(state) < TICKS  # one chunk lost, the chunks after it kept
        assert state.t[-1] == pytest.approx(1.5 + 0.01 * (TICKS - 1))
    info = read_info(path)
    assert not info.complete and info.problem and info.damage


@pytest.mark.parametrize("name", list(DAMAGES))
def test_report_script_gives_one_line_and_exit_2(intact, tmp_path, name, capsys):
    path = damaged_copy(intact, name, tmp_path)
    rc = _script("report").main([str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("report.py: ") and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()


def test_report_script_reads_past_a_damaged_chunk_when_allowed(intact, tmp_path, capsys):
    path = damaged_copy(intact, "chunk", tmp_path)
    rc = _script("report").main([str(path), "--out", str(tmp_path / "out"),
                                 "--allow-truncated", "--no-rates"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert "report.py: warning: " in captured.err and "is damaged" in captured.err
    assert (tmp_path / "out" / "kpis.json").is_file()


@pytest.mark.parametrize("name", sorted(READABLE))
def test_recover_keeps_the_readable_chunks_and_names_what_was_lost(intact, tmp_path, name):
    path = damaged_copy(intact, name, tmp_path)
    result = recover(path, tmp_path / "fixed.mcap")
    check_layout(tmp_path / "fixed.mcap")
    kept = result.summary.counts
    assert 0 < kept[itf.TOPIC_STATE] <= TICKS
    assert result.damage and not result.source_complete
    if name in ("record-length", "chunk"):  # one chunk lost, its time span named
        total = sum(expected_counts(TICKS).values())  # what the intact file holds
        assert result.lost_messages == total - result.summary.message_count > 0
        (damage,) = result.damage
        assert damage.before_ns is not None and damage.after_ns is not None
        assert damage.before_ns < damage.after_ns


def test_one_corrupt_chunk_loses_only_that_chunk(intact, tmp_path):
    """The issue's case: one flipped byte early in the file ended recovery there."""
    data = intact.read_bytes()
    path = tmp_path / "flip.mcap"
    path.write_bytes(data[:2000] + bytes([data[2000] ^ 0xFF]) + data[2001:])
    result = recover(path, tmp_path / "fixed.mcap")
    assert result.summary.counts[itf.TOPIC_STATE] > TICKS * 0.8


@pytest.mark.parametrize("name", sorted(set(DAMAGES) - READABLE))
def test_recover_writes_nothing_when_nothing_is_readable(intact, tmp_path, name, capsys):
    path = damaged_copy(intact, name, tmp_path)
    target = tmp_path / "fixed.mcap"
    rc = _script("bag_recover").main([str(path), str(target)])
    err = capsys.readouterr().err
    assert rc == 1 and err.startswith("bag_recover.py: ") and err.count("\n") == 1, err
    assert not target.exists()


def test_recover_script_says_what_was_kept_and_lost(intact, tmp_path, capsys):
    path = damaged_copy(intact, "chunk", tmp_path)
    rc = _script("bag_recover").main([str(path), str(tmp_path / "fixed.mcap")])
    out = capsys.readouterr().out
    assert rc == 0
    assert "was damaged" in out and "kept " in out and ", lost " in out
    assert "damaged bytes " in out and "messages lost between " in out
