"""A launcher killed by SIGKILL leaves no node running: every process
`GraphProcesses.start` starts asks the kernel for a SIGTERM when its parent dies
(`graph_processes.stop_with_parent`, prctl PR_SET_PDEATHSIG), which a node handles
as its normal stop (no traceback in its log)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from functools import partial
from pathlib import Path

import pytest

from lpre_controller.bench import graph_processes
from lpre_controller.bench.graph_processes import (
    parent_death_preexec,
    signal_exit_code,
    stop_with_parent,
)
from rosproc import HELPERS

ROOT = HELPERS.parent.parent
NODES = ("recorder", "preproc", "controller", "conversion", "actuator", "plant")
RUN = ("--controller", "lqr", "--from", "1.5", "--t-end", "3.0", "--no-report",
       "--timeout", "60")

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="PR_SET_PDEATHSIG is Linux's")


def _start_time(pid: int) -> int | None:
    """When pid started (/proc/PID/stat, clock ticks); None when it has exited. A zombie
    (reparented to init, not reaped yet) has exited."""
    try:
        os.kill(pid, 0)
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = stat[stat.rfind(")") + 2:].split()  # fields 3.. of proc(5): state first
    return None if fields[0] in ("Z", "X") else int(fields[19])


def _running(procs: dict[str, tuple[int, int]]) -> dict[str, int]:
    """The processes of procs ({name: (pid, start time)}) still running: the same PID
    and start time (a reused PID is another process)."""
    return {name: pid for name, (pid, t) in procs.items() if _start_time(pid) == t}


def _wait_gone(procs: dict[str, tuple[int, int]], timeout_s: float) -> dict[str, int]:
    """The processes still running after timeout_s (none: at once)."""
    deadline = time.monotonic() + timeout_s
    while (left := _running(procs)) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left


@linux_only
def test_a_child_gets_sigterm_when_its_parent_is_killed(tmp_path):
    """A parent started with the function's preexec_fn, SIGKILLed: its `sleep 60` child
    (left to init) is gone within 5 s."""
    pid_file = tmp_path / "child.pid"
    parent = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import subprocess, time
        from pathlib import Path
        from lpre_controller.bench.graph_processes import parent_death_preexec
        child = subprocess.Popen(["sleep", "60"], preexec_fn=parent_death_preexec())
        Path({str(pid_file)!r}).write_text(str(child.pid))
        time.sleep(60)
        """)], cwd=ROOT)
    child = None
    try:
        deadline = time.monotonic() + 30
        while not pid_file.exists() or not pid_file.read_text():
            assert parent.poll() is None and time.monotonic() < deadline, "no child"
            time.sleep(0.02)
        pid = int(pid_file.read_text())
        t = _start_time(pid)
        assert t is not None, "the child did not start"
        child = {"sleep": (pid, t)}
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(5)
        assert not _wait_gone(child, 5.0), "the child outlived its parent"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        for pid in _running(child or {}).values():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


@linux_only
def test_a_child_whose_parent_died_before_prctl_exits_at_once():
    """The race: the parent gone before prctl ran (here: a parent PID that is not the
    child's), no signal would come, so the child exits before its exec."""
    prctl = graph_processes._linux_prctl()
    assert prctl is not None
    child = subprocess.Popen(["sleep", "60"], preexec_fn=partial(stop_with_parent, -1, prctl))
    try:
        assert child.wait(5) == signal_exit_code(signal.SIGTERM)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


def test_no_parent_death_signal_off_linux_or_off_the_main_thread(monkeypatch):
    """Elsewhere nothing is done (no preexec_fn), and no crash; a child started from
    another thread is not tied to it (it would be stopped when that thread ends)."""
    from_thread: list[object] = []
    worker = threading.Thread(target=lambda: from_thread.append(parent_death_preexec()))
    worker.start()
    worker.join()
    assert from_thread == [None]
    monkeypatch.setattr(sys, "platform", "darwin")
    assert parent_death_preexec() is None


def _wait_for_nodes(proc: subprocess.Popen, out: Path, ready: bool) -> dict[str, tuple[int, int]]:
    """{name: (pid, start time)} once DIR/pids.json lists every node and each runs (and,
    with ready, the plant has logged "ready:")."""
    plant_log = out / "logs" / "plant.log"
    deadline = time.monotonic() + 120
    while True:
        if proc.poll() is not None:
            pytest.fail(f"the launcher ended before its graph ran:\n{proc.communicate()[0]}")
        if time.monotonic() > deadline:
            pytest.fail("the graph did not start within 120 s")
        try:
            pids = json.loads((out / "pids.json").read_text())
        except (FileNotFoundError, json.JSONDecodeError):  # not yet, or being rewritten
            pids = {}
        procs = {name: (pid, t) for name, pid in pids.items()
                 if (t := _start_time(pid)) is not None}
        if (set(NODES) <= set(procs) and len(procs) == len(pids)
                and (not ready or (plant_log.exists() and "ready:" in plant_log.read_text()))):
            return procs
        time.sleep(0.02)


def _start_gate(pid: int) -> Path | None:
    """The plant's start gate folder (the launcher's temporary folder, left by a
    launcher killed by SIGKILL), from its command line."""
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().decode()
    except (FileNotFoundError, ProcessLookupError):
        return None
    for arg in cmdline.split("\0"):
        if arg.startswith("start_gate:="):
            gate = Path(arg.removeprefix("start_gate:=").strip("'"))
            return gate.parent if gate.parent.name.startswith("lpre_gate_") else None
    return None


@linux_only
@pytest.mark.ros
@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.parametrize("ready", [False, True], ids=["starting", "running"])
def test_the_launcher_killed_by_sigkill_leaves_no_node_running(ros_env, tmp_path, ready):
    """SIGKILL to sil.py's PID alone, while the nodes start (the plant not yet running: no
    watchdog of theirs would ever fire) or mid-run: every PID of pids.json ends within
    10 s, none with a traceback in its log; mid-run the recorder finalises run.mcap."""
    from lpre_plant.recording.reader import read_vectors

    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "sil.py"), *RUN,
                             "--out", str(out)], env=ros_env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    procs: dict[str, tuple[int, int]] = {}
    gate = None
    try:
        procs = _wait_for_nodes(proc, out, ready)
        gate = _start_gate(procs["plant"][0])
        os.kill(proc.pid, signal.SIGKILL)
        text, _ = proc.communicate(timeout=10)
        assert proc.returncode == -signal.SIGKILL, text
        left = _wait_gone(procs, 10.0)
    finally:
        if proc.poll() is None:  # failed before the kill: the launcher stops its graph
            proc.terminate()
            proc.communicate(timeout=60)
        for pid in _running(procs).values():  # a survivor, stopped by its PID
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        if gate is not None:
            shutil.rmtree(gate, ignore_errors=True)
    assert not left, f"still running 10 s after the launcher's SIGKILL: {left}"
    for log in (out / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(), f"{log}:\n{log.read_text()}"
    if ready:
        assert len(read_vectors(out / "run.mcap")["/lpre/state"].t) > 0  # finalised, readable
