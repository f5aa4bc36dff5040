#!/usr/bin/env python3
"""CPU per message: rclpy's executor against the bench's InputPump, message objects
against the serialized bytes the graph's nodes send now.

A publisher process sends N signed /lpre/state messages at about 1 kHz (the plant's
tick) to a subscriber process that checks each as the nodes do; three ways, interleaved:
message objects served by `SingleThreadedExecutor.spin_once`, message objects served by
`lpre_plant.graph.input_pump.InputPump`, and the bytes of `lpre_plant.graph.wire` on
both sides with the pump. The subscriber reports its process CPU time per message, the
publisher its CPU per publish (`lpre_plant.graph.transport_benchmark`). This script runs
both roles too (--role, hidden). Each pair runs on a reserved ROS domain.

Usage: scripts/bench_transport.py [-n 3000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import sys

from lpre_plant.cli import arg_types
from lpre_plant.cli.tables import print_rows
from lpre_plant.graph.transport_benchmark import (
    MODES,
    TransportBenchmarkError,
    publisher,
    subscriber,
    transport_rows,
)


def main() -> int:
    ap = arg_types.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=arg_types.positive_int, default=3000, help="messages per pair")
    ap.add_argument("--repeat", type=arg_types.positive_int, default=3)
    ap.add_argument("--role", choices=("pub", "sub"), help=argparse.SUPPRESS)
    ap.add_argument("--mode", choices=MODES, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role == "pub":
        print(json.dumps(publisher(args.mode, args.n)), flush=True)
        return 0
    if args.role == "sub":
        print(json.dumps(subscriber(args.mode, args.n)), flush=True)
        return 0
    return print_rows(lambda: transport_rows([sys.executable, __file__], args.n, args.repeat),
                      (TransportBenchmarkError,))


if __name__ == "__main__":
    sys.exit(main())
