"""mypy (pinned in requirements.lock, configured in pyproject.toml) finds nothing in src/."""

from __future__ import annotations

import subprocess
import sys


def test_mypy_is_clean_over_the_three_libraries(repo_root):
    # mypy's incremental cache (.mypy_cache/) keeps a re-run to a few seconds.
    result = subprocess.run(
        [sys.executable, "-m", "mypy"],
        cwd=repo_root,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, f"mypy:\n{result.stdout}{result.stderr}"
    assert "Success: no issues found" in result.stdout
