"""The SIL graph launcher: every node its own process, run, supervised, stopped by PID, reported.

`run_sil(run, root)` is what scripts/sil.py (and through it scripts/run_sil.sh)
does. First everything it is told is checked, before anything on disk is
touched: the output folder (`lpre_plant.cli.output_folder.check_run_folder`: a
run writes into a fresh folder; a folder that is not empty only with
``overwrite``, which clears the old run's files) and the setpoint (the start
sequence needs its u_r); a refusal is one line and EXIT_REFUSED. Every
process runs on one ROS_DOMAIN_ID (the environment's, else a free one reserved
for the run; `graph_processes.graph_session`, which scripts/sil.py opens before
anything else and hands in, else run_sil after its checks) with localhost-only
discovery and the run's fresh key
(`lpre_plant.graph.authentication.RUN_KEY_ENV`); the recorder, the
preprocessor, the controller, the throttle node (if asked), the conversion, the
actuator and the plant start together (the plant's imports and set-up off the
critical path), their Fast DDS participants announcing themselves every 0.25 s
(`NODE_DISCOVERY_PROFILE`); the plant begins only when the launcher opens its start gate (a
file), once the preprocessor has published its reference, the recorder has
recorded it (and the throttle node and the live view are ready).

Foreign publishers: the launcher's own node (`lpre_plant.graph.publishers.PublisherWatch`)
lists the publishers of the contract's topics that are not the topic's owner before the
plant starts and every second during the run (`graph_processes.ForeignCheck`), and names
each (node, topic) in one line. In lockstep one on an input topic
(`publishers.input_topics()`) fails the run, unless ``allow_foreign``: then the run goes
on, the keyed nodes dropping its messages. After the run the nodes' drop counts (their
last log lines) go into kpis.json as ``dropped_messages``.

Supervision: a node that ends before the run's end (the plant's exit 0), with
any exit code, fails the run at once (polled every 50 ms), naming the node and
its log; so does a plant that ends with a non-zero code, the time limit, or a
node that ends badly when stopped. SIGINT, SIGTERM and SIGHUP to the launcher
stop every node and end it with 128 + the signal's number (`StopSignals`).
Each node runs in its own session and is stopped by its process group
(SIGINT, then SIGTERM, then SIGKILL), so the recorder finalises DIR/run.mcap;
then scripts/report.py writes DIR/kpis.json and the plots. Logs of every node
go to DIR/logs/NAME.log, the PIDs to DIR/pids.json (rewritten at every start).

The node parameter files are the packages' own (importlib.resources), so the
launcher finds them in a source tree, a pip install or a colcon install alike;
the recorder and report scripts are run from `root`/scripts/.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from lpre_controller.bench.executors import single_thread_environment
from lpre_controller.bench.graph_processes import (
    MIDDLEWARE_ENV,
    ForeignCheck,
    GraphProcesses,
    GraphSession,
    LogWaitTimeout,
    RunStopped,
    StopSignals,
    graph_session,
    parent_death_preexec,
    ros_domain,
    signal_exit_code,
)
from lpre_controller.bench.operating_points import THROTTLE_END_S, Setpoint4, point_setpoint
from lpre_controller.bench.scenario import Scenario
from lpre_controller.bench.schedule import ThrottleProfile
from lpre_controller.registry import tuning_file
from lpre_plant.cli.output_folder import check_run_folder, prepare_run_folder
from lpre_plant.errors import ModelError, OutputFolderError
from lpre_plant.graph.authentication import RUN_KEY_ENV, new_run_key
from lpre_plant.graph.contract import TOPIC_REFERENCE
from lpre_plant.model.faults import Faults
from lpre_plant.model.run_config import HANDOVER_S, RunConfig
from lpre_plant.model.sensors import SensorSpec
from lpre_preproc.errors import SetpointError

__all__ = [
    "EXIT_FAILED",
    "EXIT_REFUSED",
    "FASTDDS_PROFILES_ENV",
    "NODE_DISCOVERY_PROFILE",
    "PREPROC_PUBLISHED",
    "SilRun",
    "foreign_is_fatal",
    "ros_domain",
    "run_parameters",
    "run_setpoint",
    "run_sil",
    "scenario_sil_run",
    "sil_params_file",
    "start_sections",
]

#: Exit code of a run that failed (a node, the time limit, the report).
EXIT_FAILED = 1
#: Exit code of a refused input (a setpoint the preprocessor refuses, an unusable
#: output folder), before anything on disk is touched and any process starts.
EXIT_REFUSED = 2
#: The plant's wait, once the graph is matched, before its first tick (its `settle_s`;
#: alone it waits 1 s). Under the launcher every other node has been up and matched for
#: seconds when the gate opens, so the plant's own matching is all that is left: both
#: sides of a DDS match complete within milliseconds on loopback [est; 0.1 s ran without a
#: stall in the measured runs]; 0.25 s keeps a margin for a loaded machine.
PLANT_SETTLE_S = 0.25
#: What the preprocessor node logs when it has published its reference.
PREPROC_PUBLISHED = "reference published"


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
    overwrite: bool = False  # a non-empty out holding an old run: clear its files first
    allow_foreign: bool = False  # go on with a foreign publisher on an input topic
    t_start_s: float = 0.0  # the whole start-up; HANDOVER_S: the continuous window alone
    handover_s: float = HANDOVER_S  # the start sequencer hands over to the controller
    faults: Faults = field(default_factory=Faults)  # the run's faults (a scenario's)
    sensors: SensorSpec = field(default_factory=SensorSpec)  # what /lpre/state measures
    estimator: str = "none"  # the controller steps on the measurement, or a Kalman estimate
    # the throttle node's profile and rate limit (None: its defaults)
    throttle_profile: ThrottleProfile | None = None
    throttle_rate_max_per_s: float | None = None
    live_port: int | None = None  # serve the run to Foxglove on 127.0.0.1:PORT
    scenario: str | None = None  # the scenario's name, for the record

    @property
    def mode(self) -> str:
        return "realtime" if self.realtime else "lockstep"


def scenario_sil_run(scenario: Scenario, **options: Any) -> SilRun:
    """The SilRun of a scenario (`bench.scenario`): its setpoint or throttle profile, seed,
    start, hand-over, end, faults and sensors; `options` are the launch's own (controller,
    out, mode, ...) and may override the seed and t_start_s (default 0: the whole
    start-up, whatever window the scenario's in-process runs start at)."""
    fields: dict[str, Any] = dict(
        setpoint=scenario.target_setpoint(), seed=scenario.seed, start=scenario.start,
        handover_s=scenario.handover_s, t_end_s=scenario.t_end_s, faults=scenario.faults,
        sensors=scenario.sensors, scenario=scenario.name, throttle=scenario.throttle is not None,
        throttle_profile=scenario.throttle,
        throttle_rate_max_per_s=(scenario.throttle_rate_max_per_s
                                 if scenario.throttle is not None else None))
    fields.update({k: v for k, v in options.items() if v is not None})
    return SilRun(**fields)


def start_sections(setpoint: Sequence[float]) -> list[float]:
    """The setpoint's u_r, where the start sequence ramps the valves: the same
    preprocessor core the preproc node serves, solved here so that the plant,
    actuator and controller derive the same state at t_start from parameters.
    SetpointError when the preprocessor refuses the setpoint."""
    from lpre_preproc.equilibrium import build_preprocessor

    return [float(v) for v in build_preprocessor().solve(tuple(setpoint)).u_r]


def run_parameters(run: SilRun) -> dict[str, Any]:
    """The parameters every run node shares: seed, mode, the recorder as an extra
    subscriber, the start sections, the window and the hand-over (SetpointError when
    the start sequence's setpoint is refused, ModelError naming the parameter for a
    window or hand-over the run cannot have)."""
    # every output is heard by the recorder too: nodes wait for it before starting
    params: dict[str, Any] = {"seed": run.seed, "mode": run.mode,
                              "extra_subscribers": 1 if run.record else 0,
                              "t_start_s": float(run.t_start_s),
                              "handover_s": float(run.handover_s),
                              "faults": json.dumps(run.faults.to_mapping()),
                              "sensors": json.dumps(run.sensors.to_mapping())}
    if run.t_end_s is not None:
        params["t_end_s"] = run.t_end_s
    elif run.throttle:
        params["t_end_s"] = THROTTLE_END_S
    # the nodes would refuse the same: say it once, before any of them starts
    RunConfig(seed=run.seed, t_start_s=params["t_start_s"],
              t_end_s=params.get("t_end_s", RunConfig().t_end_s), handover_s=run.handover_s,
              faults=run.faults, sensors=run.sensors)
    if run.start == "reference":
        params["start_sections"] = start_sections(run.setpoint)
    return params


def _say(text: str, error: bool = False) -> None:
    print(f"sil: {text}", file=sys.stderr if error else sys.stdout, flush=True)


def foreign_is_fatal(run: SilRun) -> bool:
    """A foreign publisher on an input topic fails a lockstep run unless allowed."""
    return not (run.realtime or run.allow_foreign)


#: The environment variable Fast DDS 2.x (ROS 2 Jazzy's) reads its default XML profiles from.
FASTDDS_PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
#: The Fast DDS profile of the run's nodes (not of the launcher's watch): each participant
#: announces itself every 0.25 s instead of every 3 s (Fast DDS's default). Why: without
#: it the plant's graph matched 1.2 to 2.6 s after the start gate, or the recorder had the
#: latched reference 2.3 to 3.8 s after it was published, in 14 of 23 runs, against 0 of
#: 11 with it (2026-12-18, load average 0.7 to 4.6; launch to ready 4.6 to 5.1 s with it): most
#: likely a peer that missed a new node's first announcements (six processes starting at
#: once on two cores) found it only at the next one. The watch keeps the default,
#: as do foreign participants: DISCOVERY_SETTLE_S is measured for those. The cost: a
#: participant's announcement goes to 32 localhost ports (rmw_fastrtps' LOCALHOST range),
#: 4 times a second instead of once every 3 s; the run's wall time did not move with it
#: (scripts/bench_sil.py, adjacent calls: median 2.09 s against 2.06 s without).
NODE_DISCOVERY_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="lpre_sil_node" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>250000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
"""


def _graph_environment(domain: int, profile: Path | None = None) -> dict[str, str]:
    """The nodes' environment: the run's domain, localhost discovery, Fast DDS and a
    fresh run key (RUN_KEY_ENV), the same for every node of this run only; `profile`
    (a file holding NODE_DISCOVERY_PROFILE) as their Fast DDS profile unless the
    environment names one of its own already; one BLAS thread per node unless the
    environment says otherwise (`executors.single_thread_environment`).

    Why one thread: a node's vectors and matrices are small, and OpenBLAS's second
    thread, woken by a product above its threshold, waits for more work on the other
    core, busy, before it sleeps: with two (this machine's default) the controller
    process spent 0.35 to 0.39 s of CPU per 3 s run in threads besides its own, against
    0.05 to 0.07 s with one (2026-12-18, two runs each), on two cores that the six
    processes share. scripts/bench_sil.py's in-process run, which the graph is measured
    against, uses one thread too (`single_thread_numerics`)."""
    env = single_thread_environment(
        dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1"))
    for k, v in MIDDLEWARE_ENV.items():
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v
    env[RUN_KEY_ENV] = new_run_key()
    if profile is not None and not env.get(FASTDDS_PROFILES_ENV):
        env[FASTDDS_PROFILES_ENV] = str(profile)
    return env


def _start_nodes(graph: GraphProcesses, run: SilRun, params: dict[str, Any], bag: Path,
                 signals: StopSignals, live_gate: Path) -> None:
    """Every process but the plant, in the order the graph's discovery needs."""
    sil_params = sil_params_file()
    starts: list[tuple[str, list[str], dict[str, Any], Path | None]] = []
    if run.record:
        starts.append(("recorder", ["scripts/record.py"], {"output": str(bag)}, None))
    starts.append(("preproc", ["-m", "lpre_preproc.preproc_node"],
                   {"setpoint": list(run.setpoint)}, None))
    if run.live_port is not None:
        starts.append(("live_view", ["-m", "lpre_plant.recording.live_view_node"],
                       {"port": run.live_port, "mode": run.mode,
                        "start_gate": str(live_gate),
                        # the named JSON channels cost the view a JSON encoding per message:
                        # in lockstep that CPU is taken from the run (the layout reads
                        # data[i], which the raw channels carry)
                        "named": run.realtime}, None))
    starts.append(("controller", ["-m", "lpre_controller.controller_node"],
                   {**params, "controller": run.controller, "estimator": run.estimator,
                    # lockstep throttling: each closed-loop step waits for its reference
                    "reference_each_step": run.throttle and not run.realtime},
                   tuning_file()))
    if run.throttle:
        starts.append(("throttle", ["-m", "lpre_controller.throttle_node"],
                       _throttle_parameters(run, params), None))
    starts.append(("conversion", ["-m", "lpre_plant.conversion_node"],
                   params, sil_params))
    starts.append(("actuator", ["-m", "lpre_plant.actuator_node"], params, sil_params))
    for name, cmd, node_params, params_file in starts:
        signals.check()
        graph.start(name, cmd, node_params, params_file)


def _throttle_parameters(run: SilRun, params: dict[str, Any]) -> dict[str, Any]:
    """The throttle node's: its listeners, the run's mode and window, and the profile."""
    out: dict[str, Any] = {"subscribers": 2 if run.record else 1, "mode": run.mode}
    if run.throttle_profile is not None:
        out["profile"] = [float(v) for pt in run.throttle_profile.points for v in pt]
    if run.throttle_rate_max_per_s is not None:
        out["rate_max_per_s"] = float(run.throttle_rate_max_per_s)
    return out


def _wait_until_heard(graph: GraphProcesses, run: SilRun, signals: StopSignals,
                      t0: float) -> None:
    """The plant starts the run once the nodes hear each other, which says nothing
    of the recorder and the preprocessor: on a loaded machine their discovery can
    take seconds, and the run (1 to 2 s) would end before the latched reference is
    recorded. The preprocessor must have published its reference, the recorder
    have recorded it, the throttle node's first setpoints be heard by the
    preprocessor (and recorder). RuntimeError naming the node when a wait fails."""
    waits = [("preproc", PREPROC_PUBLISHED,
              "the preprocessor published no reference")]
    if run.record:
        waits.append(("recorder", f'"event": "first", "topic": "{TOPIC_REFERENCE}"',
                      f"the recorder recorded no {TOPIC_REFERENCE}"))
    if run.throttle:
        waits.append(("throttle", "ready:", "the throttle node did not get ready"))
    if run.live_port is not None:
        waits.append(("live_view", '"event": "ready"', "the live view did not start"))
    for name, text, what in waits:
        left = max(0.0, run.timeout_s - (time.monotonic() - t0))
        try:
            graph.wait_for_log(name, text, left, check=signals.check)
        except LogWaitTimeout:
            raise RuntimeError(f"{what} within {run.timeout_s:g} s; "
                               f"see {graph.log_path(name)}") from None
    if run.live_port is not None:
        _say(f"live view: {_live_url(graph.log_path('live_view'))} (Foxglove: open a "
             "connection, Foxglove WebSocket; layout docs/foxglove/lpre_layout.json)")


def _open_live_gate(graph: GraphProcesses, run: SilRun, signals: StopSignals, t0: float,
                    live_gate: Path) -> str | None:
    """The live view may subscribe once the plant has logged "ready:": every wait that
    counts subscriptions is over by then. None, or why the run failed meanwhile."""
    left = max(0.0, run.timeout_s - (time.monotonic() - t0))
    try:
        graph.wait_for_log("plant", "ready:", left, check=signals.check)
    except LogWaitTimeout:
        return f"the plant did not get ready within {run.timeout_s:g} s; see " \
               f"{graph.log_path('plant')}"
    except RuntimeError as err:
        return str(err)
    live_gate.touch()
    return None


def _live_url(log: Path) -> str:
    """The url of the live view's JSON `ready` line in its log."""
    for line in log.read_text(errors="replace").splitlines():
        with contextlib.suppress(ValueError):
            doc = json.loads(line)
            if isinstance(doc, dict) and doc.get("event") == "ready":
                return str(doc.get("url"))
    return "(see the live view's log)"


def _watch(graph: GraphProcesses, run: SilRun, signals: StopSignals, t0: float,
           foreign: ForeignCheck) -> str | None:
    """Until the plant ends: None when it completed the run, else why the run failed
    (a node that ended before the run's end, with any code, a foreign publisher, or the
    time limit)."""
    plant = graph.procs["plant"]
    while True:
        signals.check()
        if (why := foreign(time.monotonic())) is not None:
            return why
        rc = plant.poll()
        if rc is not None:
            if rc == 0:  # a last look: a publisher discovered late still counts
                return foreign()
            return f"plant exited with code {rc}; see {graph.log_path('plant')}"
        gone = graph.ended(exclude=("plant",))
        if gone is not None:
            return (f"{gone[0]} exited with code {gone[1]} before the end of the run; "
                    f"see {graph.log_path(gone[0])}")
        if time.monotonic() - t0 > run.timeout_s:
            return (f"the run did not end within {run.timeout_s:g} s (--timeout); "
                    f"see {graph.log_path('plant')}")
        time.sleep(0.05)


def _stop_failures(graph: GraphProcesses, codes_before: dict[str, int | None]) -> str | None:
    """After stop_all: a node that ended badly when stopped (the recorder's file may
    not be finalised; a node that needed SIGKILL or printed an error)."""
    for name, p in graph.procs.items():
        if codes_before.get(name) is None and p.returncode not in (0, None):
            return (f"{name} exited with code {p.returncode} when stopped; "
                    f"see {graph.log_path(name)}")
    return None


def _settle_discovery(graph: GraphProcesses, signals: StopSignals,
                      foreign: ForeignCheck) -> str | None:
    """Before the plant starts: the launcher's watch has seen the graph long enough to
    know a foreign publisher that was there before the launch (publishers.
    DISCOVERY_SETTLE_S; the nodes' own start usually takes longer). Then a look: the
    run's failure (foreign publisher, a node gone) or None."""
    while (left := foreign.settle_left_s()) > 0.0:
        signals.check()
        gone = graph.ended()
        if gone is not None:
            return (f"{gone[0]} exited with code {gone[1]} before the run began; "
                    f"see {graph.log_path(gone[0])}")
        time.sleep(min(left, 0.05))
    return foreign()


def _run_graph(graph: GraphProcesses, run: SilRun, params: dict[str, Any], bag: Path,
               signals: StopSignals, foreign: ForeignCheck) -> str | None:
    """Start the nodes, the plant last, and watch them until the plant ends; stop
    them all; None for a completed run, else why it failed (RunStopped on a signal)."""
    t0 = time.monotonic()
    failure: str | None = None
    gate_dir = tempfile.mkdtemp(prefix="lpre_gate_")
    gate = Path(gate_dir) / "go"
    try:
        _start_nodes(graph, run, params, bag, signals, Path(gate_dir) / "live")
        # the plant imports and builds meanwhile; it begins once the gate file exists
        graph.start("plant", ["-m", "lpre_plant.plant_node"],
                    {**params,
                     "ready_outputs_subscribers": (1 if run.record else 0)
                     + (1 if run.throttle and not run.realtime else 0),
                     "start_gate": str(gate), "settle_s": PLANT_SETTLE_S},
                    sil_params_file())
        try:
            _wait_until_heard(graph, run, signals, t0)
        except RuntimeError as err:
            failure = str(err)
        if failure is None:
            failure = _settle_discovery(graph, signals, foreign)
        if failure is None:
            gate.touch()
            if run.live_port is not None:
                failure = _open_live_gate(graph, run, signals, t0, Path(gate_dir) / "live")
            if failure is None:
                failure = _watch(graph, run, signals, t0, foreign)
            if failure is None:
                _say(f"run complete, {time.monotonic() - t0:.1f} s wall from launch")
    finally:
        codes = {name: p.poll() for name, p in graph.procs.items()}
        _say(graph.stop_all().describe())
        shutil.rmtree(gate_dir, ignore_errors=True)
    return failure or _stop_failures(graph, codes)


def _report(bag: Path, out: Path, root: Path, signals: StopSignals) -> int:
    """scripts/report.py in its own session, stopped by PID on a stop signal and by the
    kernel if the launcher dies (with the run's faults, when it has any, so the plots
    mark their onsets)."""
    faults = out / "faults.json"
    extra = ["--faults", str(faults)] if faults.exists() else []
    rep = subprocess.Popen([sys.executable, "scripts/report.py", str(bag), "--out", str(out),
                            *extra], cwd=root, start_new_session=True,
                           preexec_fn=parent_death_preexec())
    try:
        while rep.poll() is None:
            signals.check()
            time.sleep(0.05)
    finally:
        if rep.poll() is None:
            os.killpg(rep.pid, signal.SIGTERM)
            rep.wait()
    return rep.returncode


def _describe_drops(drops: dict[str, dict[str, dict[str, int]]]) -> str:
    """``lpre_controller: /lpre/state 12 unsigned, 3 duplicate; ...``."""
    return "; ".join(
        f"{node}: " + ", ".join(f"{topic} " + ", ".join(f"{n} {cause}" for cause, n in
                                                        sorted(causes.items()))
                                for topic, causes in sorted(by_topic.items()))
        for node, by_topic in sorted(drops.items()))


def _record_drops(kpis: Path, drops: dict[str, dict[str, dict[str, int]]]) -> None:
    """kpis.json gains "dropped_messages": {node: {topic: {cause: n}}} (empty: none)."""
    doc = json.loads(kpis.read_text())
    doc["dropped_messages"] = drops
    kpis.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")


def _launch(run: SilRun, root: Path, params: dict[str, Any], signals: StopSignals,
            session: GraphSession | None) -> int:
    out = run.out
    bag = out / "run.mcap"
    if len(run.faults):  # the run's record of its faults: the report marks their onsets
        (out / "faults.json").write_text(json.dumps(run.faults.to_mapping(), indent=2) + "\n")
    with contextlib.ExitStack() as stack:
        if session is None:
            session = stack.enter_context(graph_session(os.environ.get("ROS_DOMAIN_ID")))
        dom = session.domain
        _say(f"controller {run.controller}, setpoint {run.setpoint}, seed {run.seed}, "
             f"{run.mode}, ROS_DOMAIN_ID {dom}, output {out}/")
        profile = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="lpre_dds_")))
        (profile / "nodes.xml").write_text(NODE_DISCOVERY_PROFILE)
        graph = GraphProcesses(_graph_environment(dom, profile / "nodes.xml"), out / "logs",
                               root, out / "pids.json")
        failure = _run_graph(graph, run, params, bag, signals, ForeignCheck(
            session.watch, fatal=foreign_is_fatal(run),
            say=lambda text: _say(text, error=True)))
    if failure is not None:
        _say(f"the run failed: {failure}", error=True)
        return EXIT_FAILED
    signals.check()
    drops = graph.drop_counts()
    if drops:
        total = sum(n for by_topic in drops.values() for c in by_topic.values()
                    for n in c.values())
        _say(f"the nodes dropped {total} message(s): {_describe_drops(drops)}")
    if run.record and run.report:
        if _report(bag, out, root, signals) != 0:
            _say("the run completed but scripts/report.py failed (its message is above)",
                 error=True)
            return EXIT_FAILED
        _record_drops(out / "kpis.json", drops)
    if not run.record:
        _say(f"done (not recorded); logs in {out}/logs/")
    elif not run.report:
        _say(f"recording {bag}; logs in {out}/logs/")
    else:
        _say(f"recording {bag}; KPIs {out / 'kpis.json'}; plots {out}/*.png")
    return 0


def run_sil(run: SilRun, root: Path, session: GraphSession | None = None) -> int:
    """Launch, run, stop and report one SIL run (module docstring); the exit code:
    0 done, EXIT_FAILED a failed run or report, EXIT_REFUSED a refused setpoint or
    output folder (nothing on disk touched), 128 + N when stopped by signal N
    (SIGINT 130, SIGTERM 143, SIGHUP 129; every node stopped, the recording
    finalised). `root` holds scripts/record.py and scripts/report.py and is every
    process's cwd. `session`: the run's domain and watch, opened by the caller
    before (scripts/sil.py: first of all, so that the watch's DISCOVERY_SETTLE_S runs
    while the rest is imported and checked); None: opened here once the run is
    checked."""
    with StopSignals() as signals:
        try:
            try:
                check_run_folder(run.out, run.overwrite)
                params = run_parameters(run)
            except OutputFolderError as err:
                _say(f"--out refused: {err}", error=True)
                return EXIT_REFUSED
            except SetpointError as err:
                _say(f"setpoint {run.setpoint} refused: {err}", error=True)
                return EXIT_REFUSED
            except ModelError as err:
                _say(f"run refused: {err}", error=True)
                return EXIT_REFUSED
            signals.check()
            try:
                prepare_run_folder(run.out, run.overwrite)
            except OutputFolderError as err:
                _say(f"--out refused: {err}", error=True)
                return EXIT_REFUSED
            return _launch(run, root, params, signals, session)
        except RunStopped as stop:
            _say(f"stopped by {signal.Signals(stop.signum).name}: every node stopped, the run "
                 f"is incomplete (logs and any recording in {run.out}/)", error=True)
            return signal_exit_code(stop.signum)
