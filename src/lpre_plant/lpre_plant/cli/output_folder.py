"""Output folders of the bench's scripts: checked before anything is computed or
written, one line for each refusal.

* `check_output_folder(path)` (no disk writes): the folder exists as a writable
  directory, or its nearest existing parent is one; a path under a file, a file
  itself or a read-only place is an `OutputFolderError`.
* `check_run_folder(path, overwrite)`: a SIL run writes into a fresh folder, so
  a folder that is not empty is refused unless `overwrite`; even then, a folder
  holding anything a run does not write (`is_run_file`) is refused, so that
  ``--overwrite`` never deletes a file the bench did not make.
* `prepare_run_folder(path, overwrite)`: clears the old run's files
  (`overwrite`), creates the folder and proves it writable.
* `make_output_folder(path)`: creates the folder and proves it writable (the
  campaign and comparison scripts, before they compute anything).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from lpre_plant.errors import OutputFolderError

__all__ = [
    "RUN_FILES",
    "check_output_folder",
    "check_run_folder",
    "is_run_file",
    "make_output_folder",
    "prepare_run_folder",
]

#: What one SIL run writes into its folder, besides its plots (*.png).
RUN_FILES = ("run.mcap", "kpis.json", "pids.json", "faults.json", "logs")


def check_output_folder(path: Path) -> None:
    """OutputFolderError unless path is, or can be created as, a writable directory."""
    if path.exists():
        if not path.is_dir():
            raise OutputFolderError(f"{path} exists and is not a directory")
        where = path
    else:
        where = path.parent
        while not where.exists() and where != where.parent:
            where = where.parent
        if not where.is_dir():
            raise OutputFolderError(f"{path} cannot be created: {where} is a file")
    if not os.access(where, os.W_OK | os.X_OK):
        raise OutputFolderError(f"{path} cannot be written: {where} is read-only")


def is_run_file(entry: Path) -> bool:
    """True for what a run writes: RUN_FILES, plots, and logs/ holding only *.log files."""
    if entry.name == "logs":
        return entry.is_dir() and not entry.is_symlink() and all(
            f.suffix == ".log" and f.is_file() for f in entry.iterdir())
    if entry.is_symlink() or not entry.is_file():
        return False
    return entry.name in RUN_FILES or entry.suffix == ".png"


def check_run_folder(path: Path, overwrite: bool) -> None:
    """check_output_folder, and a run's fresh-folder rule (module docstring)."""
    check_output_folder(path)
    if not path.exists():
        return
    entries = sorted(path.iterdir())
    if not entries:
        return
    if not overwrite:
        raise OutputFolderError(
            f"{path} is not empty ({len(entries)} entries, e.g. {entries[0].name}); "
            f"give a new folder, or --overwrite to replace the run in it")
    foreign = [e.name for e in entries if not is_run_file(e)]
    if foreign:
        raise OutputFolderError(
            f"{path} holds {', '.join(foreign[:3])}, which no run writes; "
            f"--overwrite clears only a run's files: give a new folder")


def _probe(path: Path) -> None:
    with tempfile.TemporaryFile(dir=path):
        pass


def make_output_folder(path: Path) -> None:
    """Create path (with its parents) and prove it writable; OutputFolderError if not."""
    check_output_folder(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        _probe(path)
    except OSError as err:
        raise OutputFolderError(
            f"{path} cannot be written: {err.strerror or err}") from None


def prepare_run_folder(path: Path, overwrite: bool) -> None:
    """check_run_folder, then clear the old run's files (overwrite) and make the folder."""
    check_run_folder(path, overwrite)
    try:
        if overwrite and path.exists():
            for entry in path.iterdir():
                if entry.is_dir():
                    shutil.rmtree(entry)
                else:
                    entry.unlink()
    except OSError as err:
        raise OutputFolderError(
            f"{path}: the old run's files cannot be removed: {err.strerror or err}") from None
    make_output_folder(path)
