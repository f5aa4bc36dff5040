"""scripts/run_sil.sh and scripts/test.sh: argument checks, honest exit codes, venv reuse."""

from __future__ import annotations

import subprocess

import pytest

USAGE = 64


def run_script(repo_root, name, *args, timeout_s=120):
    return subprocess.run(
        ["bash", str(repo_root / "scripts" / name), *args],
        cwd=repo_root,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


def test_run_sil_help_lists_the_design_options(repo_root):
    result = run_script(repo_root, "run_sil.sh", "--help")

    assert result.returncode == 0
    for option in ("--controller", "--point", "--setpoint", "--seed", "--start", "--throttle",
                   "--realtime", "--out"):
        assert option in result.stdout
    for output in ("run.mcap", "kpis.json", ".png"):
        assert output in result.stdout


BAD_ARGUMENTS = [
    ("--controller mpcc", "--controller must be one of mpc, pid, lqr, ol; got 'mpcc'"),
    ("--controller", "--controller needs a value"),
    ("--point peak", "--point must be nominal, minimum or maximum; got 'peak'"),
    ("--setpoint 1 5.25 6", "--setpoint needs 4 numbers"),
    ("--setpoint 1 5.25 6 -1", "MR_GG must be a positive number; got '-1'"),
    ("--setpoint 1 nan 6 1", "MR_PI must be a positive number; got 'nan'"),
    ("--point nominal --setpoint 1 5.25 6 1", "either --point or --setpoint, not both"),
    ("--seed 1.5", "--seed must be an integer 0..4294967295; got '1.5'"),
    ("--start target", "--start must be reference or nominal; got 'target'"),
    ("--start", "--start needs a value"),
    ("--out=", "--out needs a directory"),
    ("--out README.md", "--out 'README.md' exists and is not a directory"),
    ("--fast", "unrecognised argument '--fast'"),
]


@pytest.mark.parametrize(
    ("args", "message"), BAD_ARGUMENTS, ids=[args for args, _ in BAD_ARGUMENTS]
)
def test_run_sil_rejects_bad_arguments(repo_root, args, message):
    result = run_script(repo_root, "run_sil.sh", *args.split())

    assert result.returncode == USAGE
    assert message in result.stderr
    assert "bootstrap" not in result.stderr  # refused before any set-up


@pytest.mark.slow
def test_test_sh_fails_when_no_test_is_collected(repo_root):
    result = run_script(repo_root, "test.sh", "tests/project/test_lint.py",
                        "-k", "no_test_has_this_name")

    assert result.returncode == 5
    assert "collected no tests" in result.stderr
