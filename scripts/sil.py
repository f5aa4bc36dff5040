#!/usr/bin/env python3
"""Start the whole SIL graph, each node its own process, run it, stop it, report.

Called by scripts/run_sil.sh (which sets up the venv); usable on its own:

    scripts/sil.py --controller mpc --point nominal --out runs/demo

Every process runs on one ROS_DOMAIN_ID (the environment's, else a free one
reserved for the run) with localhost-only discovery. The plant waits until
the graph is ready, runs the whole start-up from the start command (t = 0:
the start sequencer on the controller side, the hand-over at --handover,
default 1.5 s, the closed loop to 3 s; --from 1.5 runs the continuous window
alone, from the sequence replayed in process); then every other
process is stopped by its PID (SIGINT, then SIGTERM, then SIGKILL), the
recorder finalises DIR/run.mcap and scripts/report.py writes DIR/kpis.json
and the plots. Logs of every node go to DIR/logs/. DIR must be new or empty
(--overwrite: replace the old run in it). A node that ends before the run's
end fails the run, naming it; so does, in lockstep, a publisher of an input topic that
is not its owner (--allow-foreign-publishers: named, and the run goes on). The
launcher itself is `lpre_controller.bench.sil_graph.run_sil`.

Exit status: 0 done, 1 the run or its report failed, 2 a bad option, a refused
setpoint or output folder, 128 + N stopped by signal N (130 SIGINT, 143
SIGTERM, 129 SIGHUP).

The run's ROS domain and the launcher's watch of foreign publishers come first, before
the options are parsed: the plant may start only once the watch has seen the graph for
4 s (`lpre_plant.graph.publishers.DISCOVERY_SETTLE_S`), so that wait runs from here,
beside the imports, the checks and the nodes' start. A bad option or a refusal still
ends before any node starts and before anything on disk is touched.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import NoReturn

# rclpy and no numpy: everything else is imported once the watch exists (main)
from lpre_controller.bench.graph_processes import GraphSession, graph_session

ROOT = Path(__file__).resolve().parent.parent


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    # here, not at the top: the choices and types import numpy and the model (main)
    from lpre_controller.bench.operating_points import POINT_NAMES, RUN_START_S
    from lpre_controller.registry import ControllerKind
    from lpre_plant.cli.arg_types import (
        ArgumentParser,
        float_above,
        int64,
        nonnegative_float,
        output_folder,
        port_number,
        positive_float,
    )
    from lpre_plant.model.run_config import HANDOVER_S

    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", choices=[k.value for k in ControllerKind], default="mpc")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--point", choices=sorted(POINT_NAMES), default=None)
    g.add_argument("--setpoint", type=positive_float, nargs=4,
                   metavar=("P_CC", "MR_PI", "MR_CC", "MR_GG"))
    g.add_argument("--scenario", metavar="NAME|FILE.yaml",
                   help="run a scenario of the library (--list-scenarios) or a file: its "
                        "setpoint or throttle profile, seed, hand-over, faults and sensors")
    g.add_argument("--list-scenarios", action="store_true",
                   help="list the scenario library, a line each, and exit")
    ap.add_argument("--seed", type=int64, default=None,
                    help="dispersion seed, int64 (negative: nominal; default -1, or the "
                         "scenario's)")
    ap.add_argument("--estimator", choices=("none", "kalman"), default="none",
                    help="the controller steps on the measured state (none) or on a "
                         "steady-state Kalman estimate (with noisy sensors)")
    ap.add_argument("--live", type=port_number, nargs="?", const=8765, default=None,
                    metavar="PORT", help="serve the run live to Foxglove on "
                    "ws://127.0.0.1:PORT (default 8765; docs/foxglove/README.md)")
    ap.add_argument("--start", choices=("reference", "nominal"), default="reference",
                    help="start sequence towards the setpoint's u_r (default) or u = 1")
    ap.add_argument("--realtime", action="store_true", help="wall-clock paced, latest inputs")
    ap.add_argument("--out", type=output_folder, default=None,
                    help="output folder, new or empty")
    ap.add_argument("--overwrite", action="store_true",
                    help="--out may hold an old run: its files are removed first")
    ap.add_argument("--no-record", action="store_true", help="run without the recorder")
    ap.add_argument("--no-report", action="store_true", help="skip scripts/report.py")
    ap.add_argument("--timeout", type=positive_float, default=120.0,
                    help="wall-time limit of the run [s]")
    ap.add_argument("--t-end", type=float_above(RUN_START_S, " s"), default=None,
                    help="end of the run [s] (default 3; 8.6 with --throttle)")
    ap.add_argument("--from", dest="t_start", type=nonnegative_float, default=0.0,
                    metavar="T", help="start the run at T s, on the 10 ms grid, at most the "
                    "hand-over (default 0: the whole start-up; 1.5: the continuous window)")
    ap.add_argument("--handover", type=positive_float, default=None, metavar="S",
                    help="the start sequencer hands over to the controller at S s "
                         f"(default {HANDOVER_S}; after the last ignition, on the 10 ms grid)")
    ap.add_argument("--throttle", action="store_true",
                    help="after the start-up, play the default throttle profile on "
                         "/lpre/setpoint (lpre_controller.throttle_node)")
    ap.add_argument("--allow-foreign-publishers", action="store_true",
                    help="go on when a node outside the graph publishes on an input topic "
                         "(the keyed nodes drop its messages); default: the run fails")
    return ap.parse_args(argv)


#: Options after which nothing runs: no domain is reserved and no watch made for them.
NO_RUN_OPTIONS = ("-h", "--help", "--list-scenarios")


def main(argv: list[str] | None = None) -> int:
    words = sys.argv[1:] if argv is None else argv
    if any(w in NO_RUN_OPTIONS for w in words):
        return run_from_options(parse_args(argv), None)
    # the domain and the watch first (module docstring): the watch exists 0.3 to 0.5 s
    # after the launcher's start on this machine, against 0.7 to 1.1 s when it came
    # after the imports and the checks (2026-12-18)
    with graph_session(os.environ.get("ROS_DOMAIN_ID")) as session:
        return run_from_options(parse_args(argv), session)


def run_from_options(args: argparse.Namespace, session: GraphSession | None) -> int:
    """The run the options ask for, on the session's domain and watch (None: run_sil
    opens one once the run is checked) (exit code)."""
    # here, not at the top: these import numpy and the model (main)
    from lpre_controller.bench.scenario import list_scenarios, load_scenario
    from lpre_controller.bench.sil_graph import SilRun, run_setpoint, run_sil, scenario_sil_run
    from lpre_controller.errors import ScenarioError
    from lpre_plant.model.run_config import HANDOVER_S

    if args.list_scenarios:
        for name, line in list_scenarios():
            print(f"{name:30s} {line}")
        return 0
    if args.out is None:
        refuse("--out is required (a new or empty folder)")
    launch = dict(controller=args.controller, out=args.out, realtime=args.realtime,
                  record=not args.no_record, report=not args.no_report,
                  timeout_s=args.timeout, overwrite=args.overwrite,
                  allow_foreign=args.allow_foreign_publishers, t_start_s=args.t_start,
                  estimator=args.estimator, live_port=args.live)
    if args.scenario is not None:
        if args.throttle or args.t_end is not None or args.start != "reference":
            refuse("--scenario sets the setpoint or throttle profile, the start and the "
                   "run's end: drop --throttle, --t-end and --start")
        try:
            scenario = load_scenario(args.scenario)
        except ScenarioError as err:
            refuse(str(err))
        run = scenario_sil_run(scenario, **launch, seed=args.seed, handover_s=args.handover)
    else:
        run = SilRun(setpoint=run_setpoint(args.point, args.setpoint),
                     seed=-1 if args.seed is None else args.seed, start=args.start,
                     t_end_s=args.t_end, throttle=args.throttle,
                     handover_s=HANDOVER_S if args.handover is None else args.handover,
                     **launch)
    return run_sil(run, ROOT, session)


def refuse(text: str) -> NoReturn:
    """One line and exit 2, as a bad option."""
    print(f"sil.py: error: {text}", file=sys.stderr)
    raise SystemExit(2)


if __name__ == "__main__":
    sys.exit(main())
