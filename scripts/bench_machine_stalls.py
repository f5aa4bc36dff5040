#!/usr/bin/env python3
"""How often this machine stalls a busy process: scripts/bench_machine_stalls.py [--seconds S].

Repeats a fixed chunk of work (20 products of two 60 x 60 matrices, about
0.15 ms) for S seconds and prints the distribution of the chunk's wall time.
Any chunk far above the median is time the process did not get, whatever it
was doing: it bounds from below the outliers of every other timing (the
slowest MPC step of a campaign, a realtime deadline miss).
"""

from __future__ import annotations

import time

import numpy as np

from lpre_plant.cli import arg_types


def main() -> None:
    ap = arg_types.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=arg_types.positive_float, default=15.0,
                    help="how long to measure [s]")
    args = ap.parse_args()
    if not args.seconds > 0.0:
        raise SystemExit("--seconds must be > 0")
    a = np.random.default_rng(0).random((60, 60))
    chunks = []
    t_end = time.perf_counter() + args.seconds
    while time.perf_counter() < t_end:
        t0 = time.perf_counter()
        for _ in range(20):
            a @ a
        chunks.append(time.perf_counter() - t0)
    w = np.array(chunks) * 1e3
    print(f"{w.size} chunks in {args.seconds:g} s: median {np.median(w):.3f} ms, "
          f"p99.9 {np.percentile(w, 99.9):.2f} ms, max {w.max():.1f} ms; "
          f"{int((w > 10).sum())} over 10 ms, {int((w > 20).sum())} over 20 ms")


if __name__ == "__main__":
    main()
