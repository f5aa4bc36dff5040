"""Benchmark of the multi-process SIL graph against the in-process loop.

`sil_benchmark_rows` runs the nominal lockstep case with all processes and the
recorder through the launcher (scripts/sil.py, given as a command), and the
same run in process, and tabulates: launch-to-ready time, wall time of the
1.5 s continuous phase, real-time factor, where the plant's time goes
(integration, publishing, waiting for the graph), the CPU each node process
spends in the phase, the controller's step time as the graph's
/lpre/controller_status reports it against the same figure in process, and the
machine's load (a shared machine: the ratios within one call are what compare).
Each graph run is followed by an in-process run, so both see the same moment of
the machine.
"""

from __future__ import annotations

import json
import os
import re
import statistics
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lpre_controller.bench.closed_loop import run_closed_loop
from lpre_controller.bench.executors import single_thread_numerics
from lpre_controller.bench.operating_points import NOMINAL_SETPOINT, RUN_END_S
from lpre_controller.registry import build_controller
from lpre_controller.step_timing import StepTimer, parse_step_line

__all__ = ["parse_plant_log", "parse_controller_log", "process_cpu_s", "step_times",
           "one_graph_run", "in_process_run", "sil_benchmark_rows"]

STAMP = re.compile(r"^\[\w+\] \[(\d+\.\d+)\] \[lpre_plant\]: (.*)$")
#: The node processes whose CPU in the phase is tabulated, in the table's order.
NODES = ("plant", "controller", "conversion", "actuator", "recorder", "preproc")


def parse_plant_log(text: str) -> dict[str, float]:
    """From the plant node's log: the epoch of its "ready:", the wall time of the run
    and its time split (integration, publishing, waiting) [s]."""
    out: dict[str, float] = {}
    for line in text.splitlines():
        m = STAMP.match(line)
        if not m:
            continue
        t, msg = float(m.group(1)), m.group(2)
        if msg.startswith("ready:"):
            out["ready_epoch"] = t
        elif msg.startswith("done:"):
            wall = re.search(r"simulated in ([\d.]+) s wall", msg)
            if wall is None:
                raise RuntimeError(f"plant log line without its wall time: {msg!r}")
            out["wall_s"] = float(wall.group(1))
        elif msg.startswith("time split:"):
            vals = [float(v) for v in re.findall(r"([\d.]+) s", msg)]
            out["integration_s"], out["publishing_s"], out["waiting_s"] = vals[:3]
    return out


#: The controller node's final line on its step times, read back (keys as
#: `in_process_run` names them).
parse_controller_log = parse_step_line


def process_cpu_s(pid: int) -> float | None:
    """User + system CPU time [s] of a live process (Linux /proc), None once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def step_times(solve_ms: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """(median, 99th percentile) [ms] of the controller's step times."""
    values = np.asarray(solve_ms, dtype=float)
    return float(np.median(values)), float(np.percentile(values, 99))


def _recorded_step_times(bag: Path) -> tuple[float, float] | None:
    """The step times the controller published in the graph (/lpre/controller_status
    as recorded, the closed-loop steps: the sequencer solves nothing), None when the run
    has no recording."""
    from lpre_plant.graph.contract import TOPIC_CONTROLLER_STATUS, ControllerPhase
    from lpre_plant.recording.reader import read_vectors

    if not bag.exists():
        return None
    series = read_vectors(bag, topics=[TOPIC_CONTROLLER_STATUS])[TOPIC_CONTROLLER_STATUS]
    closed = series.column("phase") == float(ControllerPhase.CLOSED_LOOP)
    return step_times(series.column("solve_time_ms")[closed])


class _WatchEverything:
    """A Foxglove WebSocket client (the protocol as the app speaks it) that subscribes to
    every channel the live view advertises and reads every frame until the server goes:
    the heaviest viewer a run can have."""

    def __init__(self, url: str) -> None:
        import threading

        from websockets.sync.client import connect
        from websockets.typing import Subprotocol

        self.ws = connect(url, subprotocols=[Subprotocol("foxglove.sdk.v1")], open_timeout=10)
        self.frames = 0
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        subscribed: set[int] = set()
        try:
            for frame in self.ws:
                self.frames += 1
                if isinstance(frame, str):
                    doc = json.loads(frame)
                    if doc.get("op") == "advertise":
                        subs = [{"id": 1000 + c["id"], "channelId": c["id"]}
                                for c in doc["channels"] if c["id"] not in subscribed]
                        subscribed.update(c["id"] for c in doc["channels"])
                        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        except Exception:  # noqa: BLE001 - the server closing the connection ends the watch
            return

    def close(self) -> None:
        self.ws.close()
        self.thread.join(5.0)


def one_graph_run(launcher: Sequence[str], controller: str, out: Path,
                  cwd: Path, live_port: int | None = None) -> dict[str, float]:
    """One launcher run of the whole start-up; also the CPU each node process spends from
    the plant's "ready" to the end of the run (sampled from /proc every 20 ms). With
    live_port the run is served live and watched on every channel (`_WatchEverything`).
    RuntimeError with the launcher's output when it fails."""
    launch = time.time()
    live = [] if live_port is None else ["--live", str(live_port)]
    proc = subprocess.Popen([*launcher, "--controller", controller, "--point", "nominal",
                             "--out", str(out), "--no-report", *live],
                            cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    viewer = None
    at_ready: dict[str, float] = {}
    last: dict[str, float] = {}
    plant_log_path = out / "logs" / "plant.log"
    while proc.poll() is None:
        pids_file = out / "pids.json"
        try:
            pids = json.loads(pids_file.read_text()) if pids_file.exists() else {}
        except json.JSONDecodeError:  # being written
            pids = {}
        log = plant_log_path.read_text() if plant_log_path.exists() else ""
        if live_port is not None and viewer is None and "live_view" in pids:
            live_log = out / "logs" / "live_view.log"
            if live_log.exists() and '"event": "ready"' in live_log.read_text():
                viewer = _WatchEverything(f"ws://127.0.0.1:{live_port}")
        if "done:" not in log:
            for name, pid in pids.items():
                cpu = process_cpu_s(pid)
                if cpu is None:
                    continue
                if "ready:" in log:
                    at_ready.setdefault(name, cpu)
                last[name] = cpu
        time.sleep(0.02)
    if viewer is not None:
        viewer.close()
    assert proc.stdout is not None  # started with stdout=PIPE
    text = proc.stdout.read()
    if proc.returncode != 0:
        raise RuntimeError(f"sil.py failed:\n{text}")
    info = parse_plant_log(plant_log_path.read_text())
    info["launch_to_ready_s"] = info["ready_epoch"] - launch
    if viewer is not None:
        info["viewer_frames"] = float(viewer.frames)
    steps = _recorded_step_times(out / "run.mcap")
    if steps is not None:
        info["step_median_ms"], info["step_p99_ms"] = steps
    controller_log = out / "logs" / "controller.log"
    if controller_log.exists():
        info.update(parse_controller_log(controller_log.read_text()))
    for name, cpu in last.items():
        if name in at_ready:
            info[f"cpu_{name}_s"] = cpu - at_ready[name]
    return info


def in_process_run(controller: str) -> dict[str, float]:
    """The same nominal run in process, the whole start-up from t = 0 towards the
    setpoint's u_r as the graph's: its wall time and total solve time [s] (``wall_s``,
    ``solve_s``) and its closed-loop step time's median and p99 [ms]: as the status
    reports it, and the wall and this thread's CPU time around the whole step call (as
    the controller node measures them). One BLAS thread, as the graph's nodes
    (`single_thread_numerics`; sil_graph._graph_environment)."""
    from lpre_plant.model.run_config import RunConfig
    from lpre_preproc.equilibrium import build_preprocessor

    ref = build_preprocessor().solve(NOMINAL_SETPOINT)
    single_thread_numerics()
    config = RunConfig(t_start_s=0.0, start_sections=tuple(float(v) for v in ref.u_r))
    ctl = build_controller(controller)
    timed = ctl.step = StepTimer(ctl.step)
    run = run_closed_loop(ctl, ref.x_r, ref.u_r, config)
    solve_ms = [s.solve_time_ms for s in run.closed_loop_status]
    median, p99 = step_times(solve_ms)
    cpu_median, cpu_p99 = step_times(timed.cpu_ms)
    wall_median, wall_p99 = step_times(timed.wall_ms)
    return {"wall_s": run.wall_s, "solve_s": float(np.sum(solve_ms)) / 1e3,
            "step_median_ms": median, "step_p99_ms": p99,
            "node_step_wall_median_ms": wall_median, "node_step_wall_p99_ms": wall_p99,
            "step_cpu_median_ms": cpu_median, "step_cpu_p99_ms": cpu_p99}


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def sil_benchmark_rows(launcher: Sequence[str], controller: str, repeat: int,
                       cwd: Path, live: bool = False) -> list[str]:
    """The benchmark's markdown table: `repeat` graph runs, each followed by the same run
    in process (medians of each); with `live`, each also followed by the same graph run
    served live to a viewer that watches every channel."""
    runs, ip_runs, live_runs = [], [], []
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeat):
            runs.append(one_graph_run(launcher, controller, Path(tmp) / f"run{i}", cwd))
            ip_runs.append(in_process_run(controller))
            if live:
                live_runs.append(one_graph_run(launcher, controller, Path(tmp) / f"live{i}",
                                               cwd, live_port=_free_port()))
    load_after = os.getloadavg()
    ip_wall = statistics.median(r["wall_s"] for r in ip_runs)
    ip_solve = statistics.median(r["solve_s"] for r in ip_runs)

    def med(key: str) -> float:
        return statistics.median(r[key] for r in runs)

    def spread(values: Sequence[float]) -> str:
        return " / ".join(f"{v:.3f}" for v in values)

    sim = RUN_END_S
    head = f"{controller}, nominal, 0 to 3 s, lockstep, recorder on (median of {repeat})"
    rows = [
        f"| {head} | value |",
        "|---|---|",
        f"| launch to ready [s] | {med('launch_to_ready_s'):.2f} |",
        f"| wall time of the 3 s run [s] | {med('wall_s'):.3f} |",
        f"| real-time factor | {sim / med('wall_s'):.2f} |",
        f"| plant integration [s] | {med('integration_s'):.3f} |",
        f"| plant publishing /clock, state, outputs [s] | {med('publishing_s'):.3f} |",
        f"| plant waiting for controller, conversion, actuator [s] | {med('waiting_s'):.3f} |",
        f"| of which controller solves (in-process measure) [s] | {ip_solve:.3f} |",
    ]
    for name in NODES:
        key = f"cpu_{name}_s"
        if all(key in r for r in runs):
            rows.append(f"| CPU of the {name} process during the phase [s] | {med(key):.3f} |")
    if all("step_median_ms" in r for r in runs):
        rows.append(f"| controller step in the graph, median / p99 [ms] | "
                    f"{med('step_median_ms'):.3f} / {med('step_p99_ms'):.3f} |")
    if all("step_cpu_median_ms" in r for r in runs):
        rows.append(f"| the whole step call, wall / CPU (the controller thread's), median / "
                    f"p99 [ms] | {med('node_step_wall_median_ms'):.3f} / "
                    f"{med('step_cpu_median_ms'):.3f}, {med('node_step_wall_p99_ms'):.3f} / "
                    f"{med('step_cpu_p99_ms'):.3f} |")

    def ip_med(key: str) -> float:
        return statistics.median(r[key] for r in ip_runs)

    rows += [
        f"| controller step in process, median / p99 [ms] | "
        f"{ip_med('step_median_ms'):.3f} / {ip_med('step_p99_ms'):.3f} |",
        f"| the whole step call, wall / CPU, median / p99 [ms] | "
        f"{ip_med('node_step_wall_median_ms'):.3f} / {ip_med('step_cpu_median_ms'):.3f}, "
        f"{ip_med('node_step_wall_p99_ms'):.3f} / {ip_med('step_cpu_p99_ms'):.3f} |",
        f"| in-process run, same case [s] | {ip_wall:.3f} |",
        f"| graph / in-process wall ratio | {med('wall_s') / ip_wall:.1f} |",
        f"| each run: phase wall [s] | {spread([r['wall_s'] for r in runs])} |",
        f"| each run: in process [s] | {spread([r['wall_s'] for r in ip_runs])} |",
        f"| each run: launch to ready [s] | {spread([r['launch_to_ready_s'] for r in runs])} |",
        f"| load average (1 min) before / after | {load_before[0]:.2f} / {load_after[0]:.2f} |",
    ]
    if live_runs:
        live_wall = statistics.median(r["wall_s"] for r in live_runs)
        rows += [
            f"| with --live, a viewer on every channel: wall of the run [s] | {live_wall:.3f} |",
            f"| with --live / without, same call | {live_wall / med('wall_s'):.2f} |",
            f"| each run with --live [s] | {spread([r['wall_s'] for r in live_runs])} |",
            f"| frames the viewer got (median) | "
            f"{statistics.median(r.get('viewer_frames', 0.0) for r in live_runs):.0f} |",
        ]
    return rows
