"""scripts/run_sil.sh and scripts/test.sh: argument checks, honest exit codes, venv reuse;
the Python scripts: every bad option is one line and exit 2, before anything is computed."""

from __future__ import annotations

import subprocess
import sys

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
                   "--realtime", "--out", "--overwrite"):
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
    ("--point nominal --setpoint 1 5.25 6 1", "give one of --point, --setpoint and --scenario"),
    ("--scenario nominal --point nominal", "give one of --point, --setpoint and --scenario"),
    ("--from -1", "--from must be a number of seconds >= 0; got '-1'"),
    ("--handover nan", "--handover must be a positive number of seconds; got 'nan'"),
    ("--estimator ekf", "--estimator must be none or kalman; got 'ekf'"),
    ("--live 70000", "--live PORT must be 1..65535; got '70000'"),
    ("--seed 1.5", "--seed must be an int64 integer; got '1.5'"),
    ("--seed 9223372036854775808", "--seed must be an int64 integer; got '9223372036854775808'"),
    ("--seed -9223372036854775809", "--seed must be an int64 integer"),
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


def run_python_script(repo_root, name, *args, timeout_s=120):
    return subprocess.run([sys.executable, str(repo_root / "scripts" / name), *args],
                          cwd=repo_root, capture_output=True, text=True, timeout=timeout_s)


CAMPAIGN = ("-n", "2", "--controller", "lqr", "--serial", "--no-progress", "--no-plots")
BAD_OPTIONS = [
    ("sil.py", ["--out", "OUT", "--seed", str(2**63)], "argument --seed: expected an integer"),
    ("sil.py", ["--out", "OUT", "--setpoint", "1", "inf", "6", "1"], "a finite number"),
    ("sil.py", ["--out", "OUT", "--t-end", "1.5"], "a finite number > 1.5 s"),
    ("sil.py", ["--out", "README.md/run"], "README.md is a file"),
    ("campaign.py", [*CAMPAIGN, "--out", "OUT", "--setpoint", "nan", "5.25", "6", "1"],
     "argument --setpoint: expected a finite number, got 'nan'"),
    ("campaign.py", [*CAMPAIGN, "--out", "OUT", "--seed0", str(2**63 - 1)],
     "--seed0 + n - 1 must fit int64"),
    ("campaign.py", [*CAMPAIGN, "--out", "/sys/lpre-campaign-test/out"], "cannot be written"),
    ("compare.py", ["--out", "OUT", "--seed", str(2**64)], "argument --seed: expected"),
    ("compare.py", ["--out", "README.md"], "exists and is not a directory"),
    ("replay.py", ["x.mcap", "--domain", "-1"], "argument --domain: expected a ROS domain id"),
    ("replay.py", ["x.mcap", "--linger-s", "inf"], "argument --linger-s: expected a finite"),
    ("replay.py", ["x.mcap", "--rate", "-2"], "argument --rate: expected a finite number >= 0"),
    ("replay.py", ["x.mcap", "--params-file", "/etc/passwd"], "not a ROS 2 parameters file"),
]


@pytest.mark.parametrize(("script", "args", "message"), BAD_OPTIONS,
                         ids=[f"{s}-{' '.join(a[-2:])}" for s, a, _ in BAD_OPTIONS])
def test_python_scripts_refuse_bad_options_in_one_line(repo_root, tmp_path, script, args,
                                                       message):
    out = tmp_path / "out"
    result = run_python_script(repo_root, script,
                               *[str(out) if a == "OUT" else a for a in args])

    assert result.returncode == 2, result.stdout + result.stderr
    assert message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr  # no traceback
    assert not out.exists()  # checked before anything was computed or written
