#!/usr/bin/env python3
"""Robustness campaign: N dispersed closed-loop runs, their summary and histograms.

    scripts/campaign.py -n 100 --controller mpc --out runs/campaign_mpc
    scripts/campaign.py -n 100 --controller mpc --out DIR --scheduler tcp://10.0.0.5:8786
    scripts/campaign.py -n 100 --controller pid --scenario fast_throttle_up --out DIR
    scripts/campaign.py --list-scenarios

Run i uses seed seed0 + i: `lpre_plant.model.start_sequence.draw_dispersion(seed)`
perturbs the sequence timing, the starter and plant parameters, so each run
starts the continuous phase from its own state on its own plant; with
--scenario NAME the runs are that library scenario (faults, sensors, hand-over,
window, throttle profile; lpre_controller.bench.scenario) with seed seed0 + i
in place of its own. Every run is
an in-process closed loop (`lpre_controller.bench.campaign.run_one`), several at
once: a local process pool by default (--workers, default all cores), or the
Dask cluster whose scheduler is --scheduler (--executor dask without one: a
local Dask cluster of --workers processes). Writes DIR/summary.json (with
`constraint_hold_rate`, the share of runs holding every constraint from
1.9 s to the end), DIR/runs.json (every run's KPIs), DIR/histograms.png and
DIR/envelope.png, and prints the scripts/sil.py command that re-runs each of
the worst runs in the full ROS graph. Exit status 0, 2 for bad arguments (one
line; --out is checked, and created, before any run), an unwritable --out or
an unreachable scheduler, 1 when some run raised. The work is
`lpre_controller.bench.campaign_report.run_campaign_report`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from lpre_controller.bench.campaign import START_MODES
from lpre_controller.bench.campaign_report import (
    CampaignRequest,
    RunProgress,
    format_summary,
    run_campaign_report,
)
from lpre_controller.bench.operating_points import NOMINAL_SETPOINT, RUN_END_S, RUN_START_S
from lpre_controller.bench.scenario import list_scenarios
from lpre_controller.errors import ControllerError, ScenarioError
from lpre_plant.cli.arg_types import (
    INT64_MAX,
    ArgumentParser,
    finite_float,
    int64,
    nonnegative_int,
    output_folder,
    positive_float,
    positive_int,
)
from lpre_plant.errors import OutputFolderError

CONTROLLERS = ("mpc", "pid", "lqr", "ol")


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=positive_int, default=None, help="number of runs")
    ap.add_argument("--controller", choices=CONTROLLERS, default=None)
    ap.add_argument("--out", type=output_folder, default=None, help="output folder")
    ap.add_argument("--scenario", default=None, metavar="NAME|FILE.yaml",
                    help="run this scenario (library name or file) instead of --setpoint")
    ap.add_argument("--list-scenarios", action="store_true",
                    help="list the library's scenarios and exit")
    ap.add_argument("--estimator", choices=("none", "kalman"), default="none",
                    help="feed the controller the measurement or a Kalman estimate")
    ap.add_argument("--executor", choices=("process", "dask", "serial"), default=None,
                    help="where the runs execute (default: process; dask without "
                         "--scheduler starts a local cluster of --workers processes)")
    ap.add_argument("--scheduler", default=None,
                    help="Dask scheduler address (tcp://host:port); default: local processes")
    ap.add_argument("--local-cluster", type=positive_int, default=None, metavar="K",
                    help="start a Dask LocalCluster of K worker processes on 127.0.0.1 and "
                         "run on it (what --scheduler does, on this machine)")
    ap.add_argument("--scheduler-timeout", type=positive_float, default=30.0,
                    help="seconds to wait for the Dask scheduler")
    ap.add_argument("--workers", type=positive_int, default=None,
                    help="local worker processes (default: all cores); ignored with --scheduler")
    ap.add_argument("--serial", action="store_true", help="run in this process, one by one")
    ap.add_argument("--seed0", type=int64, default=0, help="seed of the first run (int64)")
    ap.add_argument("--setpoint", type=positive_float, nargs=4, default=NOMINAL_SETPOINT,
                    metavar=("P_CC", "MR_PI", "MR_CC", "MR_GG"))
    ap.add_argument("--t-end", type=finite_float, default=RUN_END_S, help="end of each run [s]")
    ap.add_argument("--start", choices=START_MODES, default="reference",
                    help="start sequence towards the setpoint's u_r (default) or u = 1")
    ap.add_argument("--worst", type=nonnegative_int, default=5, help="worst runs listed")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    args = ap.parse_args(argv)
    if args.list_scenarios:
        return args
    for flag, value in (("-n", args.n), ("--controller", args.controller),
                        ("--out", args.out)):
        if value is None:
            ap.error(f"the following argument is required: {flag}")
    if args.executor == "serial":
        args.serial = True
    elif args.executor == "dask" and not args.scheduler and args.local_cluster is None:
        args.local_cluster = args.workers or 2
    elif args.executor == "process" and (args.scheduler or args.local_cluster):
        ap.error("--executor process excludes --scheduler and --local-cluster")
    if args.n < 1:
        ap.error(f"-n must be at least 1, got {args.n}")
    if args.workers is not None and args.workers < 1:
        ap.error(f"--workers must be at least 1, got {args.workers}")
    if args.seed0 < 0:
        ap.error(f"--seed0 must be >= 0, got {args.seed0}")
    if args.seed0 > INT64_MAX - (args.n - 1):
        ap.error(f"--seed0 + n - 1 must fit int64 (<= {INT64_MAX}), got seed0 {args.seed0} "
                 f"and n {args.n}")
    if not RUN_START_S < args.t_end <= 10.0:
        ap.error(f"--t-end must lie in ({RUN_START_S:g}, 10] s, got {args.t_end}")
    if sum(bool(v) for v in (args.serial, args.scheduler, args.local_cluster)) > 1:
        ap.error("--serial, --scheduler and --local-cluster exclude each other")
    if args.local_cluster is not None and args.local_cluster < 1:
        ap.error(f"--local-cluster must be at least 1, got {args.local_cluster}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.list_scenarios:
        for name, description in list_scenarios():
            print(f"{name}: {description}")
        return 0
    request = CampaignRequest(
        controller=args.controller, n=args.n, seed0=args.seed0, setpoint=tuple(args.setpoint),
        t_end_s=args.t_end, start=args.start, serial=args.serial, workers=args.workers,
        scheduler=args.scheduler, scheduler_timeout_s=args.scheduler_timeout,
        local_cluster=args.local_cluster, worst=args.worst, plots=not args.no_plots,
        scenario=args.scenario, estimator=args.estimator,
        command="scripts/campaign.py " + " ".join(sys.argv[1:] if argv is None else argv))
    label = f"{args.controller} campaign" + (f" ({args.scenario})" if args.scenario else "")
    progress = RunProgress(not args.no_progress, label)
    try:
        outcome = run_campaign_report(request, args.out, on_start=progress.start,
                                      on_result=progress.update)
    except (ControllerError, ScenarioError, OutputFolderError) as err:
        print(f"campaign.py: {err}", file=sys.stderr)
        return 2
    finally:
        progress.close()
    print(format_summary(outcome.summary))
    if args.t_end != RUN_END_S and args.scenario is None:
        print(f"note: runs end at {args.t_end:g} s; scripts/sil.py always runs to "
              f"{RUN_END_S:g} s")
    for r in outcome.results:
        if not r.ok:
            print(f"seed {r.spec.seed} raised: {r.error}", file=sys.stderr)
    print(f"wrote {', '.join(str(f) for f in outcome.files)}")
    return 1 if outcome.summary["n_failed_runs"] else 0


if __name__ == "__main__":
    sys.exit(main())
