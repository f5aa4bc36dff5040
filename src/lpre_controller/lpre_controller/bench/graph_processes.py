"""The node processes of one SIL run: started each in its own session, watched,
stopped by process group, never by name; the launcher's own stop signals; the run's
domain and the launcher's watch on it (`graph_session`), its looks for foreign
publishers (`ForeignCheck`) and the nodes' drop counts from their logs.

Every node is started with ``start_new_session=True``, so its PID is also its
process group and a terminal's Ctrl-C reaches only the launcher, which then
stops the graph in order (`GraphProcesses.stop_all`: SIGINT, SIGTERM, SIGKILL
to each group). `StopSignals` turns SIGINT, SIGTERM and SIGHUP to the
launcher into a flag the launcher's loops check, so a stop signal never
interrupts the stopping itself and never prints a traceback. A launcher killed
by SIGKILL (or crashed) can stop nothing: every node also asks the kernel for a
SIGTERM when the launcher dies (`stop_with_parent`, Linux), which it handles as
any other stop.

Importing this module imports rclpy, and not numpy, the model or the contract
(`lpre_plant.graph.publishers`), so scripts/sil.py opens the run's `graph_session`
before anything else.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any

from lpre_plant.graph.publishers import (
    DISCOVERY_SETTLE_S,
    ForeignPublisher,
    PublisherWatch,
    input_topics,
)

__all__ = ["DROP_LINE", "FOREIGN_CHECK_S", "ForeignCheck", "GraphProcesses", "GraphSession",
           "StopReport",
           "LogWaitTimeout", "MIDDLEWARE_ENV", "PR_SET_PDEATHSIG", "TEARDOWN_S", "RunStopped",
           "STOP_SIGNALS", "StopSignals", "graph_session", "parent_death_preexec",
           "ros_domain", "signal_exit_code", "stop_with_parent"]

#: Every node's last log line (node_support.run_node): its inputs' drops by topic and cause.
DROP_LINE = re.compile(
    r"^\[(?P<node>[^\]\s]+)\] dropped (?P<n>\d+) message\(s\) (?P<json>\{.*\})\s*$")

#: How long a stopped node may take after its final line (its middleware's teardown:
#: destroying the node, shutting rclpy down) [s]. Measured: 0.19 to 0.27 s (preprocessor,
#: conversion, actuator alone, SIGINT; /tmp script of 2026-12-18); 1 s leaves a margin.
TEARDOWN_S = 1.0
#: Wall time between two looks for foreign publishers during the run [s].
FOREIGN_CHECK_S = 1.0

#: The signals that stop the launcher (and so the graph): Ctrl-C, kill, a closed terminal.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def signal_exit_code(signum: int) -> int:
    """The shell's code for a process ended by signum: 128 + its number (130, 143, 129)."""
    return 128 + int(signum)


#: prctl(2)'s option (linux/prctl.h): the signal a process gets when its parent dies.
PR_SET_PDEATHSIG = 1


def stop_with_parent(parent_pid: int, prctl: Callable[..., int],
                     sig: int = signal.SIGTERM) -> None:
    """In a child between fork and exec (a Popen ``preexec_fn``): the kernel sends it
    `sig` when its parent dies.

    Why: the launcher stops its nodes itself on a stop signal, but SIGKILL (or a hard
    crash) leaves it no time, and its nodes ran on as orphans (stopped only by their own
    watchdogs, never before the plant has started). The setting survives exec, and a
    node's SIGTERM is its normal stop (node_support.run_node). The parent may have died
    before prctl ran: then the child has been reparented already and no signal will
    come, so it exits at once (its parent is no longer `parent_pid`). The kernel sends
    the signal when the *thread* that forked the child ends: start children from the
    parent's main thread (`parent_death_preexec` sees to it). `prctl` is resolved in the
    parent: the child loads no library (another of the parent's threads, a DDS one, may
    have held the loader's lock at the fork).
    """
    prctl(PR_SET_PDEATHSIG, sig, 0, 0, 0)
    if os.getppid() != parent_pid:
        os._exit(signal_exit_code(sig))


@functools.cache
def _linux_prctl() -> Callable[..., int] | None:
    """libc's prctl, in this process's symbols (None: not found)."""
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    prctl.argtypes = [ctypes.c_int, *[ctypes.c_ulong] * 4]
    prctl.restype = ctypes.c_int
    return prctl


def parent_death_preexec(sig: int = signal.SIGTERM) -> Callable[[], None] | None:
    """The ``preexec_fn`` that ties a child to the calling process (`stop_with_parent`),
    or None, which does nothing: not Linux (no prctl), or not the main thread (the child
    would be stopped when the calling thread ends, not the process)."""
    if not sys.platform.startswith("linux"):
        return None
    prctl = _linux_prctl()
    if prctl is None or threading.current_thread() is not threading.main_thread():
        return None
    return functools.partial(stop_with_parent, os.getpid(), prctl, sig)


class LogWaitTimeout(RuntimeError):
    """`GraphProcesses.wait_for_log` ran out of time (every process still running)."""


class RunStopped(Exception):
    """The launcher was asked to stop (a STOP_SIGNALS signal) while it waited."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


class StopSignals:
    """While active, SIGINT, SIGTERM and SIGHUP set `received` (the first one wins)."""

    def __init__(self) -> None:
        self.received: int | None = None
        self._old: dict[int, Any] = {}

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        if self.received is None:
            self.received = signum

    def check(self) -> None:
        """RunStopped once a stop signal has come."""
        if self.received is not None:
            raise RunStopped(self.received)

    def __enter__(self) -> StopSignals:
        for sig in STOP_SIGNALS:
            self._old[sig] = signal.signal(sig, self._on_signal)
        return self

    def __exit__(self, kind: type[BaseException] | None, err: BaseException | None,
                 tb: TracebackType | None) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


#: What the middleware reads from the environment: the same for the nodes and the watch.
MIDDLEWARE_ENV: dict[str, str | None] = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                                         "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
                                         "ROS_LOCALHOST_ONLY": None}


@contextlib.contextmanager
def ros_domain(env_value: str | None) -> Iterator[int]:
    """The run's ROS domain: the environment's, else one reserved while the run lasts."""
    if env_value:
        yield int(env_value)
        return
    from domain_coordinator import domain_id

    with domain_id() as d:
        yield int(d)


@dataclass(frozen=True)
class StopReport:
    """How `GraphProcesses.stop_all` went: its wall time [s], by process the signal it
    took beyond SIGINT (none: it ended on SIGINT), and any still running after SIGKILL."""

    seconds: float
    forced: dict[str, str]
    left: tuple[str, ...] = ()

    def describe(self) -> str:
        """One line: "every node stopped in 0.55 s", and any that had to be forced."""
        if self.left:
            text = (f"stopping took {self.seconds:.2f} s and left {', '.join(self.left)} "
                    "running after SIGKILL")
        else:
            text = f"every node stopped in {self.seconds:.2f} s"
        if self.forced:
            text += " (" + "; ".join(f"{n}: {how}" for n, how in self.forced.items()) + ")"
        return text


@dataclass(frozen=True)
class GraphSession:
    """The run's ROS domain and the launcher's watch on it (`graph_session`)."""

    domain: int
    watch: PublisherWatch


@contextlib.contextmanager
def graph_session(env_value: str | None) -> Iterator[GraphSession]:
    """The run's domain (`ros_domain`: env_value, else reserved) and the launcher's
    `PublisherWatch` on it (MIDDLEWARE_ENV), both held while the block runs.

    The plant may start only once the watch has seen the graph for DISCOVERY_SETTLE_S
    (`ForeignCheck.settle_left_s`), so the sooner it is made, the sooner a run can start:
    scripts/sil.py opens the session before its options are parsed, and the wait runs
    while the launcher imports, checks the run and starts the nodes. The session starts
    no process and writes nothing in a run's folder, so a refusal made after it still
    comes before any node starts and before the folder is touched.
    """
    with ros_domain(env_value) as dom, PublisherWatch(dom, MIDDLEWARE_ENV) as watch:
        yield GraphSession(dom, watch)


class ForeignCheck:
    """The run's looks for foreign publishers (a `PublisherWatch`): each one named once
    through `say`, and the verdict. ``fatal``: a foreign publisher on an input topic fails
    the run (lockstep, not allowed); else it is only named."""

    def __init__(self, watch: PublisherWatch | None, fatal: bool,
                 say: Callable[[str], None], period_s: float = FOREIGN_CHECK_S) -> None:
        self.watch, self.fatal, self.say, self.period_s = watch, fatal, say, period_s
        self.named: set[ForeignPublisher] = set()
        self.next_s = 0.0

    def settle_left_s(self) -> float:
        """Seconds until the watch has seen the graph for DISCOVERY_SETTLE_S: a foreign
        publisher that was there before the run is named by then."""
        return 0.0 if self.watch is None else max(0.0, DISCOVERY_SETTLE_S - self.watch.age_s())

    def __call__(self, now_s: float | None = None) -> str | None:
        """Look now (or, with now_s, when period_s has passed since the last look);
        the run's failure for a foreign publisher on an input topic when fatal, else None."""
        if self.watch is None or (now_s is not None and now_s < self.next_s):
            return None
        self.next_s = (time.monotonic() if now_s is None else now_s) + self.period_s
        found = self.watch.foreign()
        for f in found:
            if f not in self.named:
                self.named.add(f)
                self.say(f"foreign publisher: {f.describe()}")
        bad = [f for f in found if f.topic in input_topics()]
        if not bad or not self.fatal:
            return None
        return ("foreign publisher(s) on the graph's input topics: "
                f"{'; '.join(f.describe() for f in bad)} (--allow-foreign-publishers: go on, "
                "the keyed nodes drop their messages)")


def ros_value(v: object) -> str:
    """A parameter value as rcl parses `-p NAME:=VALUE` (YAML): lists as JSON arrays, a
    string as a single-quoted YAML scalar (so JSON text stays one string), the rest as
    written."""
    if isinstance(v, list | tuple):
        return json.dumps(v)
    if isinstance(v, str):
        return "'" + v.replace("'", "''") + "'"
    return str(v)


class GraphProcesses:
    """The node processes of one run, started and stopped by PID (process group)."""

    def __init__(self, env: dict[str, str], logs: Path, cwd: Path,
                 pids_file: Path | None = None) -> None:
        """pids_file: rewritten with {name: pid} after every start."""
        self.env, self.logs, self.cwd, self.pids_file = env, logs, cwd, pids_file
        self.procs: dict[str, subprocess.Popen] = {}
        logs.mkdir(parents=True, exist_ok=True)

    def log_path(self, name: str) -> Path:
        return self.logs / f"{name}.log"

    def start(self, name: str, module_or_script: list[str], params: dict[str, object],
              params_file: Path | None = None) -> None:
        """Start process `name` (``python MODULE_OR_SCRIPT --ros-args ...``) in its own
        session, tied to this process: it gets SIGTERM if the launcher dies
        (`stop_with_parent`). Call it from the main thread."""
        ros = ["--ros-args"]
        if params_file is not None:
            ros += ["--params-file", str(params_file)]
        for k, v in params.items():
            ros += ["-p", f"{k}:={ros_value(v)}"]
        cmd = [sys.executable, *module_or_script, *ros]
        with open(self.log_path(name), "w") as log:  # the child keeps its own descriptor
            self.procs[name] = subprocess.Popen(cmd, env=self.env, stdout=log,
                                                stderr=subprocess.STDOUT, cwd=self.cwd,
                                                start_new_session=True,
                                                preexec_fn=parent_death_preexec())
        if self.pids_file is not None:
            self.pids_file.write_text(
                json.dumps({n: p.pid for n, p in self.procs.items()}, indent=1))

    def _signal(self, proc: subprocess.Popen, sig: int) -> None:
        """sig to proc's process group (its session), only while proc is not reaped."""
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, sig)

    def _last_drop_line(self, name: str) -> re.Match[str] | None:
        """The last `DROP_LINE` in DIR/logs/NAME.log (None: none yet, or no log)."""
        log = self.log_path(name)
        if not log.exists():
            return None
        found = None
        for line in log.read_text(errors="replace").splitlines():
            if (m := DROP_LINE.match(line)) is not None:
                found = m
        return found

    def said_last_line(self, name: str) -> bool:
        """Whether process `name` has printed a node's final line (`DROP_LINE`, written by
        node_support.run_node after all of its work: what is left is the middleware's
        teardown)."""
        return self._last_drop_line(name) is not None

    def stop_all(self, grace_s: float = 5.0, teardown_s: float = TEARDOWN_S) -> StopReport:
        """Stop every process by its group, all at once: SIGINT, then SIGTERM, then SIGKILL;
        how long it took and what each process needed beyond SIGINT (`StopReport`).

        A node that has printed its final line and is still there teardown_s later hangs
        in the middleware's teardown (seen once in CI: 7 s, until the SIGTERM): it gets
        SIGKILL then, which loses nothing of the run."""
        t0 = time.monotonic()
        forced: dict[str, str] = {}
        last_line_at: dict[str, float] = {}  # across the phases: the teardown time holds
        for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            alive = {n: p for n, p in self.procs.items() if p.poll() is None}
            for n, p in alive.items():
                self._signal(p, sig)
                if sig != signal.SIGINT:  # the last signal it needed
                    forced[n] = signal.Signals(sig).name
            deadline = time.monotonic() + wait
            while alive and time.monotonic() < deadline:
                now = time.monotonic()
                for n, p in list(alive.items()):
                    if p.poll() is not None:
                        del alive[n]
                    elif n not in last_line_at:
                        if self.said_last_line(n):
                            last_line_at[n] = now
                    elif now - last_line_at[n] > teardown_s:
                        self._signal(p, signal.SIGKILL)
                        forced[n] = f"SIGKILL {teardown_s:g} s after its final line"
                time.sleep(0.02)
            if all(p.poll() is not None for p in self.procs.values()):
                break
        left = tuple(n for n, p in self.procs.items() if p.poll() is None)
        return StopReport(time.monotonic() - t0, forced, left)

    def ended(self, exclude: tuple[str, ...] = ()) -> tuple[str, int] | None:
        """(name, exit code) of the first process, not in exclude, that has ended."""
        for name, p in self.procs.items():
            rc = p.poll()
            if name not in exclude and rc is not None:
                return name, rc
        return None

    def log_has(self, name: str, text: str) -> bool:
        log = self.log_path(name)
        return log.exists() and text in log.read_text(errors="replace")

    def wait_for_log(self, name: str, text: str, timeout_s: float,
                     check: Callable[[], None] | None = None) -> None:
        """Until the log of process `name` holds `text`; RuntimeError if any process
        ends or timeout_s passes first. check() is called on every poll (it may raise)."""
        deadline = time.monotonic() + timeout_s
        while not self.log_has(name, text):
            if check is not None:
                check()
            gone = self.ended()
            if gone is not None:
                raise RuntimeError(f"{gone[0]} exited with code {gone[1]} before the run "
                                   f"started; see {self.log_path(gone[0])}")
            if time.monotonic() > deadline:
                raise LogWaitTimeout(f"{name} did not log {text!r} within {timeout_s} s "
                                   f"(see {self.log_path(name)})")
            time.sleep(0.05)

    def first_failure(self) -> tuple[str, int] | None:
        """(name, exit code) of the first process that ended with a non-zero code."""
        for name, p in self.procs.items():
            rc = p.poll()
            if rc is not None and rc != 0:
                return name, rc
        return None

    def drop_counts(self) -> dict[str, dict[str, dict[str, int]]]:
        """Each node's drops from its last `DROP_LINE` in DIR/logs/NAME.log, keyed by the
        node's name: ``{node: {topic: {cause: n}}}``; nodes that dropped nothing (or left no
        such line: killed) are left out."""
        out: dict[str, dict[str, dict[str, int]]] = {}
        for name in self.procs:
            found = self._last_drop_line(name)
            if found is None or int(found["n"]) == 0:
                continue
            try:
                counts = json.loads(found["json"])
            except json.JSONDecodeError:
                continue
            if isinstance(counts, dict) and counts:
                out[found["node"]] = counts
        return out
