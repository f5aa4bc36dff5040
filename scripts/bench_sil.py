#!/usr/bin/env python3
"""Benchmark of the multi-process SIL graph against the in-process loop.

Runs the nominal lockstep case, the whole start-up 0 to 3 s, with all processes
and the recorder through scripts/sil.py, and the same run in process, and prints:
launch-to-ready time, wall time of the run, real-time factor, where the plant's time
goes (integration, publishing, waiting for the graph) and the controller's step time
(`lpre_controller.bench.sil_benchmark`); --live: also the same graph run served live
to a viewer on every channel, against the run without.
Usage: scripts/bench_sil.py [--controller mpc] [--repeat N] [--live]
"""

from __future__ import annotations

import sys
from pathlib import Path

from lpre_controller.bench.sil_benchmark import sil_benchmark_rows
from lpre_controller.registry import ControllerKind
from lpre_plant.cli import arg_types
from lpre_plant.cli.tables import print_rows

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    ap = arg_types.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="mpc", choices=[k.value for k in ControllerKind])
    ap.add_argument("--repeat", type=arg_types.positive_int, default=3)
    ap.add_argument("--live", action="store_true",
                    help="also measure the run served live (--live) to a viewer")
    args = ap.parse_args()
    launcher = [sys.executable, str(ROOT / "scripts" / "sil.py")]
    return print_rows(lambda: sil_benchmark_rows(launcher, args.controller, args.repeat, ROOT,
                                                 live=args.live))


if __name__ == "__main__":
    sys.exit(main())
