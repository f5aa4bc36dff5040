#!/usr/bin/env python3
"""Benchmark of the multi-process SIL graph against the in-process loop.

Runs the nominal lockstep case with all processes and the recorder through
scripts/sil.py, and the same run in process, and prints: launch-to-ready
time, wall time of the 1.5 s continuous phase, real-time factor, where the
plant's time goes (integration, publishing, waiting for the graph) and the
controller's solve time. Usage: scripts/bench_sil.py [--controller mpc] [--repeat N]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
STAMP = re.compile(r"^\[\w+\] \[(\d+\.\d+)\] \[lpre_plant\]: (.*)$")


def plant_log(path: Path) -> dict[str, float]:
    out: dict[str, float] = {}
    for line in path.read_text().splitlines():
        m = STAMP.match(line)
        if not m:
            continue
        t, msg = float(m.group(1)), m.group(2)
        if msg.startswith("ready:"):
            out["ready_epoch"] = t
        elif msg.startswith("done:"):
            out["wall_s"] = float(re.search(r"simulated in ([\d.]+) s wall", msg).group(1))
        elif msg.startswith("time split:"):
            vals = [float(v) for v in re.findall(r"([\d.]+) s", msg)]
            out["integration_s"], out["publishing_s"], out["waiting_s"] = vals[:3]
    return out


def process_cpu_s(pid: int) -> float | None:
    """User + system CPU time [s] of a live process (Linux /proc), None once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def one_graph_run(controller: str, out: Path) -> dict[str, float]:
    """One sil.py run; also the CPU each node process spends from the plant's
    "ready" to the end of the continuous phase (sampled from /proc every 20 ms)."""
    launch = time.time()
    proc = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "sil.py"), "--controller",
                             controller, "--point", "nominal", "--out", str(out), "--no-report"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    at_ready: dict[str, float] = {}
    last: dict[str, float] = {}
    plant_log_path = out / "logs" / "plant.log"
    while proc.poll() is None:
        pids_file = out / "pids.json"
        try:
            pids = json.loads(pids_file.read_text()) if pids_file.exists() else {}
        except json.JSONDecodeError:  # being written
            pids = {}
        log = plant_log_path.read_text() if plant_log_path.exists() else ""
        if "done:" not in log:
            for name, pid in pids.items():
                cpu = process_cpu_s(pid)
                if cpu is None:
                    continue
                if "ready:" in log:
                    at_ready.setdefault(name, cpu)
                last[name] = cpu
        time.sleep(0.02)
    text = proc.stdout.read()
    if proc.returncode != 0:
        raise SystemExit(f"sil.py failed:\n{text}")
    info = plant_log(plant_log_path)
    info["launch_to_ready_s"] = info["ready_epoch"] - launch
    for name, cpu in last.items():
        if name in at_ready:
            info[f"cpu_{name}_s"] = cpu - at_ready[name]
    return info


def in_process(controller: str) -> tuple[float, float]:
    from lpre_controller.bench.closed_loop import run_closed_loop
    from lpre_controller.registry import build_controller
    from lpre_preproc.equilibrium import build_preprocessor

    ref = build_preprocessor().solve((1.0, 5.25, 6.0, 1.0))
    run = run_closed_loop(build_controller(controller), ref.x_r, ref.u_r)
    solve = float(np.sum([s.solve_time_ms for s in run.status])) / 1e3
    return run.wall_s, solve


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="mpc", choices=("mpc", "pid", "lqr", "ol"))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            runs.append(one_graph_run(args.controller, Path(tmp) / f"run{i}"))
    ip_wall, ip_solve = in_process(args.controller)

    def med(key: str) -> float:
        return statistics.median(r[key] for r in runs)

    sim = 1.5
    head = f"{args.controller}, nominal, lockstep, recorder on (median of {args.repeat})"
    print(f"| {head} | value |")
    print("|---|---|")
    print(f"| launch to ready [s] | {med('launch_to_ready_s'):.2f} |")
    print(f"| wall time of the 1.5 s continuous phase [s] | {med('wall_s'):.3f} |")
    print(f"| real-time factor | {sim / med('wall_s'):.2f} |")
    print(f"| plant integration [s] | {med('integration_s'):.3f} |")
    print(f"| plant publishing /clock, state, outputs [s] | {med('publishing_s'):.3f} |")
    print(f"| plant waiting for controller, conversion, actuator [s] | {med('waiting_s'):.3f} |")
    print(f"| of which controller solves (in-process measure) [s] | {ip_solve:.3f} |")
    for name in ("plant", "controller", "conversion", "actuator", "recorder", "preproc"):
        key = f"cpu_{name}_s"
        if all(key in r for r in runs):
            print(f"| CPU of the {name} process during the phase [s] | {med(key):.3f} |")
    print(f"| in-process run, same case [s] | {ip_wall:.3f} |")
    print(f"| graph / in-process wall ratio | {med('wall_s') / ip_wall:.1f} |")


if __name__ == "__main__":
    main()
