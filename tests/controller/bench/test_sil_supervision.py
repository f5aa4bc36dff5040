"""The launcher supervises the graph: a node that ends before the run's end, by any
signal and with any exit code, fails the run naming it; the launcher stopped by
SIGINT, SIGTERM or SIGHUP stops every node, keeps the recording and exits
128 + N; a preprocessor that never publishes is named; no node prints a
traceback when stopped."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rosproc import HELPERS

pytestmark = [pytest.mark.ros, pytest.mark.e2e, pytest.mark.slow]

ROOT = HELPERS.parent.parent
NODES = ("recorder", "preproc", "controller", "conversion", "actuator", "plant")
SHORT = ("--controller", "lqr", "--t-end", "2.5", "--no-report")


def _launch(env: dict[str, str], out: Path, *extra: str,
            script: tuple[str, ...] = (str(ROOT / "scripts" / "sil.py"),)) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *script, *SHORT, "--out", str(out), *extra],
                            env=env, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def _wait_until_running(proc: subprocess.Popen, out: Path) -> dict[str, int]:
    """The PIDs once the plant has started the run."""
    plant_log = out / "logs" / "plant.log"
    deadline = time.monotonic() + 120
    while not (plant_log.exists() and "ready:" in plant_log.read_text()):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"the graph never got ready:\n{proc.communicate()[0]}")
        time.sleep(0.02)
    return json.loads((out / "pids.json").read_text())


def _assert_all_gone(pids: dict[str, int]) -> None:
    for name, pid in pids.items():
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        pytest.fail(f"{name} (PID {pid}) is still running")


def _assert_no_traceback(out: Path, text: str) -> None:
    assert "Traceback" not in text, text
    for log in (out / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(), log


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL],
                         ids=["SIGINT", "SIGTERM", "SIGKILL"])
@pytest.mark.parametrize("node", NODES)
def test_a_node_stopped_mid_run_fails_the_run_naming_it(ros_env, tmp_path, node, sig):
    out = tmp_path / "run"
    # the recorder, asked to stop, records what still comes for up to 2 s (its drain); it
    # and the preprocessor are no link of the lockstep chain, so the run goes on without
    # them: a run long enough that they end before it does (15 s simulated, 5 s of wall
    # or more at the graph's 2 to 3 times real time: 5 s ran out within the drain in one
    # CI run, which then completed). It costs nothing: the run fails once a node has ended
    drain_s = 2.0 if node == "recorder" and sig != signal.SIGKILL else 0.0
    proc = _launch(ros_env, out, "--t-end", "15.0")
    pids = _wait_until_running(proc, out)
    t_signal = time.monotonic()
    os.kill(pids[node], sig)
    text, _ = proc.communicate(timeout=60)
    stopped_after = time.monotonic() - t_signal

    assert proc.returncode == 1, text
    assert f"the run failed: {node} exited with code" in text, text
    assert f"logs/{node}.log" in text
    # noticed within 50 ms of the node's end, the rest stopped in under 2 s
    assert stopped_after < drain_s + 3.0, text
    _assert_all_gone(pids)
    if sig != signal.SIGKILL:
        _assert_no_traceback(out, text)


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143),
                                           (signal.SIGHUP, 129)],
                         ids=["SIGINT", "SIGTERM", "SIGHUP"])
def test_the_launcher_stopped_by_a_signal_stops_every_node_and_keeps_the_recording(
        ros_env, tmp_path, sig, code):
    from lpre_plant.recording.reader import read_vectors

    out = tmp_path / "run"
    proc = _launch(ros_env, out)
    pids = _wait_until_running(proc, out)
    proc.send_signal(sig)
    text, _ = proc.communicate(timeout=60)

    assert proc.returncode == code, text
    lines = [line for line in text.splitlines() if "stopped by" in line]
    assert lines == [f"sil: stopped by {signal.Signals(sig).name}: every node stopped, the run "
                     f"is incomplete (logs and any recording in {out}/)"], text
    _assert_all_gone(pids)
    _assert_no_traceback(out, text)
    assert len(read_vectors(out / "run.mcap")["/lpre/state"].t) > 0  # finalised, readable


@pytest.mark.parametrize(("behaviour", "message"), [
    ("exit", "the run failed: preproc exited with code 0 before the run started; see "),
    ("silent", "the run failed: the preprocessor published no reference within 3 s; see "),
], ids=["exits", "never-publishes"])
def test_a_preprocessor_that_does_not_publish_is_named(ros_env, tmp_path, behaviour, message):
    out = tmp_path / "run"
    t0 = time.monotonic()
    proc = _launch(ros_env, out, "--timeout", "3",
                   script=(str(HELPERS / "sil_stand_in.py"), "preproc", behaviour))
    text, _ = proc.communicate(timeout=120)

    assert proc.returncode == 1, text
    assert message + str(out / "logs" / "preproc.log") in text, text
    assert time.monotonic() - t0 < 30.0
    _assert_all_gone(json.loads((out / "pids.json").read_text()))
    # the plant starts with the others but behind its start gate: it never began the run
    plant_log = out / "logs" / "plant.log"
    assert not plant_log.exists() or "ready:" not in plant_log.read_text()
