"""The SIL graph launcher: every node its own process, run, stopped by PID, reported.

`run_sil(run, root)` is what scripts/sil.py (and through it scripts/run_sil.sh)
does: every process runs on one ROS_DOMAIN_ID (the environment's, else a free
one reserved for the run) with localhost-only discovery; the recorder, the
preprocessor, the controller, the throttle node (if asked), the conversion and
the actuator start first, the plant last, once the recorder has the latched
reference (and the throttle node is ready). The plant runs the continuous
phase; then every other process is stopped by its PID (SIGINT, then SIGTERM,
then SIGKILL), the recorder finalises DIR/run.mcap and scripts/report.py writes
DIR/kpis.json and the plots. Logs of every node go to DIR/logs/, the PIDs to
DIR/pids.json.

The node parameter files are the packages' own (importlib.resources), so the
launcher finds them in a source tree, a pip install or a colcon install alike;
the recorder and report scripts are run from `root`/scripts/.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from lpre_controller.bench.operating_points import THROTTLE_END_S, Setpoint4, point_setpoint
from lpre_controller.registry import tuning_file
from lpre_plant.graph.contract import TOPIC_REFERENCE
from lpre_preproc.errors import SetpointError

__all__ = [
    "EXIT_FAILED",
    "EXIT_REFUSED",
    "GraphProcesses",
    "SilRun",
    "ros_domain",
    "run_parameters",
    "run_setpoint",
    "run_sil",
    "sil_params_file",
    "start_sections",
]

#: Exit code of a run that failed (a node, the time limit, the report).
EXIT_FAILED = 1
#: Exit code of a setpoint the preprocessor refuses, before any process starts.
EXIT_REFUSED = 2


def sil_params_file() -> Path:
    """lpre_plant's config/sil.yaml (the plant, actuator and conversion nodes' parameters)."""
    return Path(str(resources.files("lpre_plant") / "config" / "sil.yaml"))


def run_setpoint(point: str | None, setpoint: Sequence[float] | None) -> Setpoint4:
    """The run's setpoint: the explicit one, else the named point (nominal by default)."""
    if setpoint is not None:
        if len(setpoint) != 4:
            raise ValueError(f"a setpoint has 4 numbers (P_CC MR_PI MR_CC MR_GG); "
                             f"got {len(setpoint)}")
        return tuple(setpoint)  # type: ignore[return-value]
    return point_setpoint(point or "nominal")


@dataclass(frozen=True)
class SilRun:
    """One launch: the controller, its setpoint and the run's options."""

    controller: str
    setpoint: Setpoint4
    out: Path
    seed: int = -1
    start: str = "reference"  # start sequence towards the setpoint's u_r, or "nominal" (u = 1)
    realtime: bool = False
    record: bool = True
    report: bool = True
    timeout_s: float = 120.0
    t_end_s: float | None = None
    throttle: bool = False

    @property
    def mode(self) -> str:
        return "realtime" if self.realtime else "lockstep"


def start_sections(setpoint: Sequence[float]) -> list[float]:
    """The setpoint's u_r, where the start sequence ramps the valves: the same
    preprocessor core the preproc node serves, solved here so that the plant,
    actuator and controller derive the same state at t_start from parameters.
    SetpointError when the preprocessor refuses the setpoint."""
    from lpre_preproc.equilibrium import build_preprocessor

    return [float(v) for v in build_preprocessor().solve(tuple(setpoint)).u_r]


def run_parameters(run: SilRun) -> dict[str, Any]:
    """The parameters every run node shares: seed, mode, the recorder as an extra
    subscriber, the start sections and the end of the run (SetpointError when the
    start sequence's setpoint is refused)."""
    # every output is heard by the recorder too: nodes wait for it before starting
    params: dict[str, Any] = {"seed": run.seed, "mode": run.mode,
                              "extra_subscribers": 1 if run.record else 0}
    if run.start == "reference":
        params["start_sections"] = start_sections(run.setpoint)
    if run.t_end_s is not None:
        params["t_end_s"] = run.t_end_s
    elif run.throttle:
        params["t_end_s"] = THROTTLE_END_S
    return params


@contextlib.contextmanager
def ros_domain(env_value: str | None) -> Iterator[int]:
    """The run's ROS domain: the environment's, else one reserved while the run lasts."""
    if env_value:
        yield int(env_value)
        return
    from domain_coordinator import domain_id

    with domain_id() as d:
        yield int(d)


class GraphProcesses:
    """The node processes of one run, started and stopped by PID."""

    def __init__(self, env: dict[str, str], logs: Path, cwd: Path) -> None:
        self.env, self.logs, self.cwd = env, logs, cwd
        self.procs: dict[str, subprocess.Popen] = {}
        logs.mkdir(parents=True, exist_ok=True)

    def start(self, name: str, module_or_script: list[str], params: dict[str, object],
              params_file: Path | None = None) -> None:
        ros = ["--ros-args"]
        if params_file is not None:
            ros += ["--params-file", str(params_file)]
        for k, v in params.items():
            ros += ["-p", f"{k}:={json.dumps(v) if isinstance(v, list | tuple) else v}"]
        cmd = [sys.executable, *module_or_script, *ros]
        log = open(self.logs / f"{name}.log", "w")  # noqa: SIM115 - closed by the process end
        self.procs[name] = subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                            cwd=self.cwd, start_new_session=True)

    def stop_all(self, grace_s: float = 5.0) -> None:
        """Stop every process by its PID, all at once: SIGINT, then SIGTERM, then SIGKILL."""
        for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            alive = [p for p in self.procs.values() if p.poll() is None]
            for p in alive:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(p.pid, sig)
            deadline = time.monotonic() + wait
            for p in alive:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.wait(max(0.0, deadline - time.monotonic()))
            if all(p.poll() is not None for p in self.procs.values()):
                return

    def wait_for_log(self, name: str, text: str, timeout_s: float) -> None:
        """Until the log of process `name` holds `text`; RuntimeError if that process
        ends or timeout_s passes first."""
        log = self.logs / f"{name}.log"
        deadline = time.monotonic() + timeout_s
        while not (log.exists() and text in log.read_text()):
            if self.procs[name].poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"{name} did not log {text!r} within {timeout_s} s "
                                   f"(see {log})")
            time.sleep(0.05)

    def first_failure(self) -> tuple[str, int] | None:
        """(name, exit code) of the first process that ended with a non-zero code."""
        for name, p in self.procs.items():
            rc = p.poll()
            if rc is not None and rc != 0:
                return name, rc
        return None


def _say(text: str, error: bool = False) -> None:
    print(f"sil: {text}", file=sys.stderr if error else sys.stdout, flush=True)


def _graph_environment(domain: int) -> dict[str, str]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RMW_IMPLEMENTATION="rmw_fastrtps_cpp", PYTHONUNBUFFERED="1")
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


def _start_nodes(graph: GraphProcesses, run: SilRun, params: dict[str, Any], bag: Path) -> None:
    """Every process but the plant, in the order the graph's discovery needs."""
    sil_params = sil_params_file()
    if run.record:
        graph.start("recorder", ["scripts/record.py"], {"output": str(bag)})
    graph.start("preproc", ["-m", "lpre_preproc.preproc_node"], {"setpoint": list(run.setpoint)})
    graph.start("controller", ["-m", "lpre_controller.controller_node"],
                {**params, "controller": run.controller}, params_file=tuning_file())
    if run.throttle:
        graph.start("throttle", ["-m", "lpre_controller.throttle_node"],
                    {"subscribers": 2 if run.record else 1})
    graph.start("conversion", ["-m", "lpre_plant.conversion_node"],
                {"extra_subscribers": params["extra_subscribers"]}, sil_params)
    graph.start("actuator", ["-m", "lpre_plant.actuator_node"], params, sil_params)


def _wait_until_heard(graph: GraphProcesses, run: SilRun) -> None:
    """The plant starts the run once the nodes hear each other, which says nothing
    of the recorder and the preprocessor: on a loaded machine their discovery can
    take seconds, and the run (1 to 2 s) would end before the latched reference is
    recorded. The throttle node's first setpoints must be heard by the preprocessor
    (and recorder) too. RuntimeError when a wait fails."""
    waits = []
    if run.record:
        waits.append(("recorder", f'"event": "first", "topic": "{TOPIC_REFERENCE}"'))
    if run.throttle:
        waits.append(("throttle", "ready:"))
    for name, text in waits:
        graph.wait_for_log(name, text, run.timeout_s)


def _run_graph(graph: GraphProcesses, run: SilRun, params: dict[str, Any], bag: Path,
               t0: float) -> int | None:
    """Start the nodes, the plant last, and watch them until the plant ends, a node
    fails or the time limit passes; EXIT_FAILED when a readiness wait failed."""
    _start_nodes(graph, run, params, bag)
    try:
        _wait_until_heard(graph, run)
    except RuntimeError as err:
        _say(f"{err}; stopping the graph", error=True)
        return EXIT_FAILED
    graph.start("plant", ["-m", "lpre_plant.plant_node"],
                {**params, "ready_state_subscribers": 2 if run.record else 1}, sil_params_file())
    plant = graph.procs["plant"]
    (run.out / "pids.json").write_text(
        json.dumps({name: p.pid for name, p in graph.procs.items()}, indent=1))
    while plant.poll() is None:
        bad = graph.first_failure()
        if bad or time.monotonic() - t0 > run.timeout_s:
            why = f"{bad[0]} exited with code {bad[1]}" if bad else "time limit reached"
            _say(f"{why}; stopping the graph (logs in {run.out}/logs/)")
            break
        time.sleep(0.05)
    return None


def run_sil(run: SilRun, root: Path) -> int:
    """Launch, run, stop and report one SIL run (module docstring); the exit code:
    0 done, EXIT_FAILED a failed run or report, EXIT_REFUSED a refused setpoint.
    `root` holds scripts/record.py and scripts/report.py and is every process's cwd."""
    out = run.out
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "run.mcap"
    if bag.exists():
        bag.unlink()
    with ros_domain(os.environ.get("ROS_DOMAIN_ID")) as dom:
        _say(f"controller {run.controller}, setpoint {run.setpoint}, seed {run.seed}, "
             f"{run.mode}, ROS_DOMAIN_ID {dom}, output {out}/")
        graph = GraphProcesses(_graph_environment(dom), out / "logs", root)
        try:
            params = run_parameters(run)
        except SetpointError as err:  # refused before any process starts
            _say(f"setpoint {run.setpoint} refused: {err}", error=True)
            return EXIT_REFUSED
        t0 = time.monotonic()
        try:
            failed = _run_graph(graph, run, params, bag, t0)
            if failed is not None:
                return failed
            wall = time.monotonic() - t0
        finally:
            graph.stop_all()
    rc = graph.procs["plant"].returncode
    _say(f"plant exit code {rc}, {wall:.1f} s wall from launch to the end of the run")
    if rc != 0:
        print(f"sil: the run failed; see {out}/logs/plant.log", file=sys.stderr)
        return EXIT_FAILED
    if run.record and run.report:
        rep = subprocess.run([sys.executable, "scripts/report.py", str(bag), "--out", str(out)],
                             cwd=root)
        if rep.returncode != 0:
            print("sil: report failed", file=sys.stderr)
            return EXIT_FAILED
    if not run.record:
        _say(f"done (not recorded); logs in {out}/logs/")
    elif not run.report:
        _say(f"recording {bag}; logs in {out}/logs/")
    else:
        _say(f"recording {bag}; KPIs {out / 'kpis.json'}; plots {out}/*.png")
    return 0
