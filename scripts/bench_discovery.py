#!/usr/bin/env python3
"""How long a new participant takes to see a publisher that was on the domain first.

A publisher starts on a reserved ROS domain; then `--rounds` rounds of `-k` probe
processes start at once, as a run's nodes do, and each reports from its node's
creation when its graph lists the publisher and when the first message arrives
(`lpre_plant.graph.discovery_benchmark`). The launcher's wait before the plant starts
(publishers.DISCOVERY_SETTLE_S) is set from it. This script runs both roles too
(--role, hidden).

Usage: scripts/bench_discovery.py [-k 7] [--rounds 8]
"""

from __future__ import annotations

import argparse
import json
import sys

from lpre_plant.cli import arg_types
from lpre_plant.cli.tables import print_rows
from lpre_plant.graph.discovery_benchmark import (
    DiscoveryBenchmarkError,
    discovery_rows,
    probe,
    publisher,
)


def main() -> int:
    ap = arg_types.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-k", type=arg_types.positive_int, default=7,
                    help="probes started at once (a run has 6 to 8 processes)")
    ap.add_argument("--rounds", type=arg_types.positive_int, default=8)
    ap.add_argument("--role", choices=("pub", "probe"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role == "pub":
        publisher()
        return 0
    if args.role == "probe":
        print(json.dumps(probe()), flush=True)
        return 0
    return print_rows(lambda: discovery_rows([sys.executable, __file__], args.k, args.rounds),
                      (DiscoveryBenchmarkError,))


if __name__ == "__main__":
    sys.exit(main())
