"""ruff (configured in pyproject.toml) finds nothing in the project's Python code."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize("tree", ["src", "scripts", "tests"])
def test_ruff_check_is_clean(repo_root, tree):
    result = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--no-cache", "--output-format=concise", tree],
        cwd=repo_root,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, f"ruff check {tree}:\n{result.stdout}{result.stderr}"
