"""Start and stop the Python (ROS 2) processes of a test, always by PID.

`start_python` runs ``sys.executable`` with the environment a test gives it
(normally the ``ros_env`` fixture: a reserved ROS_DOMAIN_ID, localhost-only
discovery) and collects its stdout and stderr lines in background threads.
`stop` ends it by its PID: SIGINT, then SIGTERM, then SIGKILL, each after a
timeout. Nothing here looks processes up by name.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

#: This folder: the helper processes the tests start by path.
HELPERS = Path(__file__).resolve().parent

__all__ = ["RosProcess", "make_ros_env", "start_python", "stop"]

ROS_ENV_KEYS_DROPPED = ("ROS_LOCALHOST_ONLY", "ROS_STATIC_PEERS")


def make_ros_env(domain: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """A copy of ``base`` (default: os.environ) isolated to ROS domain ``domain``.

    Discovery stays on this host and the middleware is Fast DDS. The Jazzy
    variables that would widen discovery again are removed.
    """
    env = dict(os.environ if base is None else base)
    for key in ROS_ENV_KEYS_DROPPED:
        env.pop(key, None)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    env["PYTHONUNBUFFERED"] = "1"
    return env


@dataclass
class RosProcess:
    """A started child process and the lines it has printed so far."""

    popen: subprocess.Popen[str]
    args: list[str]
    stdout_lines: list[str] = field(default_factory=list)
    stderr_lines: list[str] = field(default_factory=list)
    _events: queue.Queue[str] = field(default_factory=queue.Queue)
    _threads: list[threading.Thread] = field(default_factory=list)

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def wait_for_line(self, predicate: Callable[[str], bool], timeout_s: float) -> str:
        """The first new stdout line satisfying ``predicate``; TimeoutError after ``timeout_s``.

        Lines read while waiting stay in ``stdout_lines``.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(
                    f"no matching line from {self.describe()} within {timeout_s} s\n"
                    + self.transcript()
                )
            try:
                line = self._events.get(timeout=min(remaining, 0.1))
            except queue.Empty:
                if self.popen.poll() is not None and self._events.empty() and self._drained():
                    raise RuntimeError(
                        f"{self.describe()} exited with {self.popen.returncode} before "
                        f"printing a matching line\n" + self.transcript()
                    ) from None
                continue
            if predicate(line):
                return line

    def wait_for_event(self, event: str, timeout_s: float) -> dict[str, object]:
        """The next stdout JSON line whose ``"event"`` is ``event``, decoded."""
        line = self.wait_for_line(lambda text: _json_event(text) == event, timeout_s)
        return json.loads(line)

    def events(self, event: str) -> list[dict[str, object]]:
        """Every JSON line with that ``"event"`` printed so far, decoded."""
        return [json.loads(line) for line in self.stdout_lines if _json_event(line) == event]

    def describe(self) -> str:
        return f"process {self.pid} ({' '.join(self.args)})"

    def transcript(self, last: int = 30) -> str:
        out = "\n".join(self.stdout_lines[-last:])
        err = "\n".join(self.stderr_lines[-last:])
        return f"--- stdout (last {last} lines)\n{out}\n--- stderr (last {last} lines)\n{err}"

    def _drained(self) -> bool:
        return not any(thread.is_alive() for thread in self._threads)


def _json_event(line: str) -> object:
    if not line.startswith("{"):
        return None
    try:
        return json.loads(line).get("event")
    except (ValueError, AttributeError):
        return None


def _pump(stream: IO[str], sink: list[str], events: queue.Queue[str] | None) -> None:
    for raw in stream:
        line = raw.rstrip("\n")
        sink.append(line)
        if events is not None:
            events.put(line)
    stream.close()


def start_python(
    args: Sequence[str | os.PathLike[str]],
    env: Mapping[str, str],
    cwd: str | os.PathLike[str] | None = None,
) -> RosProcess:
    """Run ``python ARGS...`` (this interpreter) in its own session with ``env``.

    Its own session keeps a Ctrl-C in the terminal from reaching it directly:
    the test (or its fixture) stops it with `stop`.
    """
    argv = [sys.executable, *(str(a) for a in args)]
    popen = subprocess.Popen(
        argv,
        env=dict(env),
        cwd=None if cwd is None else Path(cwd),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        bufsize=1,
        start_new_session=True,
    )
    proc = RosProcess(popen=popen, args=[str(a) for a in args])
    for stream, sink, events in (
        (popen.stdout, proc.stdout_lines, proc._events),
        (popen.stderr, proc.stderr_lines, None),
    ):
        thread = threading.Thread(target=_pump, args=(stream, sink, events), daemon=True)
        thread.start()
        proc._threads.append(thread)
    return proc


def stop(
    proc: RosProcess,
    sigint_timeout_s: float = 5.0,
    sigterm_timeout_s: float = 3.0,
    sigkill_timeout_s: float = 3.0,
) -> int:
    """End ``proc`` by its PID, escalating SIGINT -> SIGTERM -> SIGKILL; return its exit code.

    A process that has already exited is only reaped. The output threads are
    joined, so ``stdout_lines`` is complete afterwards.
    """
    steps = (
        (signal.SIGINT, sigint_timeout_s),
        (signal.SIGTERM, sigterm_timeout_s),
        (signal.SIGKILL, sigkill_timeout_s),
    )
    for sig, timeout_s in steps:
        if proc.popen.poll() is not None:
            break
        try:
            os.kill(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.popen.wait(timeout=timeout_s)
            break
        except subprocess.TimeoutExpired:
            continue
    returncode = proc.popen.wait(timeout=sigkill_timeout_s)
    for thread in proc._threads:
        thread.join(timeout=2.0)
    return returncode
