"""What a result file records besides its numbers: strict JSON values and the source revision.

`jsonable` turns NaN and inf into None and numpy scalars into Python ones, so
json.dumps writes strict JSON; `source_revision` names the git commit the
results were made with and the files under src/ and config/ changed since.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["jsonable", "source_revision"]


def jsonable(obj: Any) -> Any:
    """obj with NaN and inf as None and numpy scalars as Python ones (strict JSON)."""
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    return obj


def source_revision(root: str | os.PathLike | None = None) -> dict[str, Any]:
    """The git commit of the source tree and its uncommitted files under src/ and
    config/ (what a result was made with); {} outside a git checkout."""
    import subprocess
    from pathlib import Path

    where = Path(__file__).resolve().parent if root is None else Path(root)

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=where, capture_output=True, text=True,
                              check=True, timeout=10).stdout

    try:
        commit = git("rev-parse", "HEAD").strip()
        top = git("rev-parse", "--show-toplevel").strip()
        dirty = [line[3:] for line in git("-C", top, "status", "--porcelain", "--",
                                          "src", "config").splitlines()
                 if line and not line.startswith("??")]
    except (OSError, subprocess.SubprocessError):
        return {}
    return {"commit": commit, "uncommitted": dirty}
