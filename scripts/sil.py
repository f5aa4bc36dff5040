#!/usr/bin/env python3
"""Start the whole SIL graph, each node its own process, run it, stop it, report.

Called by scripts/run_sil.sh (which sets up the venv); usable on its own:

    scripts/sil.py --controller mpc --point nominal --out runs/demo

Every process runs on one ROS_DOMAIN_ID (the environment's, else a free one
reserved for the run) with localhost-only discovery. The plant waits until
the graph is ready, runs the continuous phase 1.5 s to 3 s; then every other
process is stopped by its PID (SIGINT, then SIGTERM, then SIGKILL), the
recorder finalises DIR/run.mcap and scripts/report.py writes DIR/kpis.json
and the plots. Logs of every node go to DIR/logs/.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from lpre_controller.registry import tuning_file
from lpre_plant.graph.contract import TOPIC_REFERENCE
from lpre_preproc.errors import SetpointError

ROOT = Path(__file__).resolve().parent.parent
SIL_PARAMS = ROOT / "src" / "lpre_plant" / "lpre_plant" / "config" / "sil.yaml"
THROTTLE_END_S = 8.6  # the end of reference_schedule.default_profile()
POINTS = {
    "nominal": (1.0, 5.25, 6.0, 1.0),
    "minimum": (0.7, 5.25, 6.0, 1.0),
    "maximum": (1.2, 5.25, 6.0, 1.0),
}


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", choices=("mpc", "pid", "lqr", "ol"), default="mpc")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--point", choices=sorted(POINTS), default=None)
    g.add_argument("--setpoint", type=float, nargs=4, metavar=("P_CC", "MR_PI", "MR_CC", "MR_GG"))
    ap.add_argument("--seed", type=int, default=-1, help="dispersion seed (negative: nominal)")
    ap.add_argument("--start", choices=("reference", "nominal"), default="reference",
                    help="start sequence towards the setpoint's u_r (default) or u = 1")
    ap.add_argument("--realtime", action="store_true", help="wall-clock paced, latest inputs")
    ap.add_argument("--out", type=Path, required=True, help="output folder")
    ap.add_argument("--no-record", action="store_true", help="run without the recorder")
    ap.add_argument("--no-report", action="store_true", help="skip scripts/report.py")
    ap.add_argument("--timeout", type=float, default=120.0, help="wall-time limit of the run [s]")
    ap.add_argument("--t-end", type=float, default=None,
                    help="end of the run [s] (default 3; 8.6 with --throttle)")
    ap.add_argument("--throttle", action="store_true",
                    help="after the start-up, play the default throttle profile on "
                         "/lpre/setpoint (lpre_controller.throttle_node)")
    return ap.parse_args(argv)


def start_sections(setpoint) -> list[float]:
    """The setpoint's u_r, where the start sequence ramps the valves: the same
    preprocessor core the preproc node serves, solved here so that the plant,
    actuator and controller derive the same state at t_start from parameters."""
    from lpre_preproc.equilibrium import build_preprocessor

    return [float(v) for v in build_preprocessor().solve(tuple(setpoint)).u_r]


@contextlib.contextmanager
def domain(env_value: str | None):
    """The run's ROS domain: the environment's, else one reserved while the run lasts."""
    if env_value:
        yield int(env_value)
        return
    from domain_coordinator import domain_id

    with domain_id() as d:
        yield int(d)


class Graph:
    """The node processes of one run, started and stopped by PID."""

    def __init__(self, env: dict[str, str], logs: Path) -> None:
        self.env, self.logs = env, logs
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
                                            cwd=ROOT, start_new_session=True)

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
        for name, p in self.procs.items():
            rc = p.poll()
            if rc is not None and rc != 0:
                return name, rc
        return None


def main(argv=None) -> int:
    args = parse_args(argv)
    setpoint = tuple(args.setpoint) if args.setpoint else POINTS[args.point or "nominal"]
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    mode = "realtime" if args.realtime else "lockstep"
    bag = out / "run.mcap"
    if bag.exists():
        bag.unlink()
    with domain(os.environ.get("ROS_DOMAIN_ID")) as dom:
        env = dict(os.environ, ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                   RMW_IMPLEMENTATION="rmw_fastrtps_cpp", PYTHONUNBUFFERED="1")
        env.pop("ROS_LOCALHOST_ONLY", None)
        print(f"sil: controller {args.controller}, setpoint {setpoint}, seed {args.seed}, "
              f"{mode}, ROS_DOMAIN_ID {dom}, output {out}/", flush=True)
        graph = Graph(env, out / "logs")
        # every output is heard by the recorder too: nodes wait for it before starting
        run = {"seed": args.seed, "mode": mode, "extra_subscribers": 0 if args.no_record else 1}
        if args.start == "reference":
            try:
                run["start_sections"] = start_sections(setpoint)
            except SetpointError as err:  # refused before any process starts
                print(f"sil: setpoint {setpoint} refused: {err}", file=sys.stderr, flush=True)
                return 2
        if args.t_end is not None:
            run["t_end_s"] = args.t_end
        elif args.throttle:
            run["t_end_s"] = THROTTLE_END_S
        t0 = time.monotonic()
        try:
            if not args.no_record:
                graph.start("recorder", ["scripts/record.py"], {"output": str(bag)})
            graph.start("preproc", ["-m", "lpre_preproc.preproc_node"],
                        {"setpoint": list(setpoint)})
            graph.start("controller", ["-m", "lpre_controller.controller_node"],
                        {**run, "controller": args.controller}, params_file=tuning_file())
            if args.throttle:
                graph.start("throttle", ["-m", "lpre_controller.throttle_node"],
                            {"subscribers": 1 if args.no_record else 2})
            graph.start("conversion", ["-m", "lpre_plant.conversion_node"],
                        {"extra_subscribers": run["extra_subscribers"]}, SIL_PARAMS)
            graph.start("actuator", ["-m", "lpre_plant.actuator_node"], run, SIL_PARAMS)
            # The plant starts the run once the nodes hear each other, which
            # says nothing of the recorder and the preprocessor: on a loaded
            # machine their discovery can take seconds, and the run (1 to 2 s)
            # would end before the latched reference is recorded. The throttle
            # node's first setpoints must be heard by the preprocessor (and
            # recorder) too.
            waits = []
            if not args.no_record:
                waits.append(("recorder", f'"event": "first", "topic": "{TOPIC_REFERENCE}"'))
            if args.throttle:
                waits.append(("throttle", "ready:"))
            try:
                for name, text in waits:
                    graph.wait_for_log(name, text, args.timeout)
            except RuntimeError as err:
                print(f"sil: {err}; stopping the graph", file=sys.stderr, flush=True)
                return 1
            graph.start("plant", ["-m", "lpre_plant.plant_node"],
                        {**run, "ready_state_subscribers": 1 if args.no_record else 2},
                        SIL_PARAMS)
            plant = graph.procs["plant"]
            (out / "pids.json").write_text(
                json.dumps({name: p.pid for name, p in graph.procs.items()}, indent=1))
            while plant.poll() is None:
                bad = graph.first_failure()
                if bad or time.monotonic() - t0 > args.timeout:
                    why = f"{bad[0]} exited with code {bad[1]}" if bad else "time limit reached"
                    print(f"sil: {why}; stopping the graph (logs in {out}/logs/)", flush=True)
                    break
                time.sleep(0.05)
            wall = time.monotonic() - t0
        finally:
            graph.stop_all()
    rc = graph.procs["plant"].returncode
    print(f"sil: plant exit code {rc}, {wall:.1f} s wall from launch to the end of the run",
          flush=True)
    if rc != 0:
        print(f"sil: the run failed; see {out}/logs/plant.log", file=sys.stderr)
        return 1
    if not args.no_record and not args.no_report:
        rep = subprocess.run([sys.executable, "scripts/report.py", str(bag), "--out", str(out)],
                             cwd=ROOT)
        if rep.returncode != 0:
            print("sil: report failed", file=sys.stderr)
            return 1
    if args.no_record:
        print(f"sil: done (not recorded); logs in {out}/logs/", flush=True)
    elif args.no_report:
        print(f"sil: recording {bag}; logs in {out}/logs/", flush=True)
    else:
        print(f"sil: recording {bag}; KPIs {out / 'kpis.json'}; plots {out}/*.png", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
