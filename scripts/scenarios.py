#!/usr/bin/env python3
"""The scenario table: every library scenario with OL, PID, LQR and MPC, in process.

    scripts/scenarios.py --out docs/scenarios.md --figures docs/img/scenarios/
    scripts/scenarios.py --out docs/scenarios.md --figures docs/img/scenarios/ \\
        --campaigns runs/scenario_campaigns --campaigns-command "..."

Each scenario (lpre_controller/config/scenarios, `bench.scenario`) runs once per
controller on its own seed, and the noisy-sensor scenarios once more with the MPC
on the Kalman filter, on a local process pool (--workers; --serial: in this
process). The table goes into --out between its generated markers (text around
them is kept; a missing file is created), one PNG per binding case into
--figures. With --campaigns DIR the hold rates of the per-scenario campaigns
under DIR (scripts/campaign.py --scenario ... --out DIR/NAME) go in too. The work
is `lpre_controller.bench.scenario_report`. Exit 0, 2 for bad arguments or an
unknown scenario, 1 when a run failed.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from lpre_controller.bench.campaign import shared_scaling
from lpre_controller.bench.executors import make_executor
from lpre_controller.bench.provenance import source_revision
from lpre_controller.bench.scenario import load_scenario
from lpre_controller.bench.scenario_report import (
    TableRequest,
    run_scenario_table,
    write_scenario_doc,
)
from lpre_controller.errors import ControllerError, ScenarioError
from lpre_plant.cli.arg_types import ArgumentParser, positive_int


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="the markdown file (docs/scenarios.md)")
    ap.add_argument("--figures", type=Path, required=True, help="folder of the PNG figures")
    ap.add_argument("--scenario", action="append", default=None, metavar="NAME",
                    help="only these scenarios (repeatable; default: the whole library)")
    ap.add_argument("--workers", type=positive_int, default=None,
                    help="local worker processes (default: all cores)")
    ap.add_argument("--serial", action="store_true", help="run in this process, one by one")
    ap.add_argument("--campaigns", type=Path, default=None, metavar="DIR",
                    help="add the hold rates of the campaigns under DIR/*/summary.json")
    ap.add_argument("--campaigns-command", default="",
                    help="the commands that made the campaigns, quoted in the document")
    args = ap.parse_args(argv)
    if args.campaigns is not None and not args.campaigns.is_dir():
        ap.error(f"--campaigns {args.campaigns}: not a folder")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    request = TableRequest(scenarios=None if args.scenario is None else tuple(args.scenario))
    command = "scripts/scenarios.py " + shlex.join(sys.argv[1:] if argv is None else argv)
    try:
        for name in request.names():
            load_scenario(name)  # a bad name or file: one line, before any run
        executor = make_executor("serial" if args.serial else "process", workers=args.workers)
    except (ControllerError, ScenarioError) as err:
        print(f"scenarios.py: {err}", file=sys.stderr)
        return 2
    source = source_revision()
    with executor:
        cases = run_scenario_table(request, executor, on_result=lambda r: print(
            f"{r.spec.scenario} {r.spec.controller}"
            f"{'' if r.spec.estimator == 'none' else ' + ' + r.spec.estimator}: "
            f"{'failed' if r.kpis is None else 'holds' if r.holds else 'does not hold'} "
            f"({r.wall_s:.1f} s)", file=sys.stderr))
    files = write_scenario_doc(cases, args.out, args.figures, command, shared_scaling(),
                               campaigns=args.campaigns,
                               campaigns_command=args.campaigns_command, source=source)
    failed = [(c.name, lab) for c in cases for lab, r in c.results.items() if not r.ok]
    for name, lab in failed:
        print(f"{name} {lab} failed: {cases_error(cases, name, lab)}", file=sys.stderr)
    print(f"wrote {', '.join(str(f) for f in files)}")
    return 1 if failed else 0


def cases_error(cases, name: str, label: str) -> str:
    r = next(c for c in cases if c.name == name).results[label]
    return (r.error or "").splitlines()[0]


if __name__ == "__main__":
    sys.exit(main())
