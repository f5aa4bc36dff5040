#!/usr/bin/env python3
"""Model report: the open-loop start-up picture and the level-to-level mismatch.

Prints the mismatch tables of docs/model.md and writes
docs/img/open_loop_startup.png (`lpre_controller.bench.model_report`).
Usage: scripts/model_report.py [--out DIR]
"""

from __future__ import annotations

import pathlib

from lpre_controller.bench.model_report import model_report
from lpre_plant.cli import arg_types


def main() -> None:
    ap = arg_types.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/img", help="folder for the PNG")
    args = ap.parse_args()
    for line in model_report(pathlib.Path(args.out)):
        print(line, flush=True)


if __name__ == "__main__":
    main()
