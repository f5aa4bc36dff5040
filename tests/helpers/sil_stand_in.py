"""scripts/sil.py with one node replaced by a stand-in that misbehaves.

    sil_stand_in.py NODE BEHAVIOUR [sil.py options ...]

NODE is a launcher name (preproc, controller, ...); BEHAVIOUR is ``exit`` (the
stand-in exits 0 at once, before publishing anything) or ``silent`` (it runs
until stopped and publishes nothing). Everything else is sil.py's own
command line, run unchanged.
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

from lpre_controller.bench.graph_processes import GraphProcesses

ROOT = Path(__file__).resolve().parent.parent.parent

STAND_INS = {
    "exit": "print('stand-in: exiting before publishing', flush=True)",
    "silent": ("import signal, time\n"
               "signal.signal(signal.SIGINT, lambda *a: exit(0))\n"
               "print('stand-in: publishing nothing', flush=True)\n"
               "time.sleep(600)"),
}


def main() -> None:
    node, behaviour, *sil_args = sys.argv[1:]
    real_start = GraphProcesses.start

    def start(self: GraphProcesses, name: str, cmd: list[str], params: dict[str, object],
              params_file: Path | None = None) -> None:
        if name == node:
            cmd, params, params_file = ["-c", STAND_INS[behaviour]], {}, None
        real_start(self, name, cmd, params, params_file)

    GraphProcesses.start = start  # type: ignore[method-assign]
    sys.argv = [str(ROOT / "scripts" / "sil.py"), *sil_args]
    runpy.run_path(sys.argv[0], run_name="__main__")


if __name__ == "__main__":
    main()
