"""``lpre-info``: print the package version and the topic contract of the bench.

Useful to check which install of lpre_plant a shell (venv or colcon install
space) picks up, and to read the vector layouts without opening DESIGN.md.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lpre_plant import __version__
from lpre_plant.graph import contract as itf


def contract() -> dict[str, object]:
    """The version, install location and every vector topic as plain data."""
    return {
        "package": "lpre_plant",
        "version": __version__,
        "location": str(Path(__file__).resolve().parent),
        "topics": {
            entry.topic: {
                "kind": entry.kind,
                "label": entry.label,
                "depth": entry.qos.depth,
                "transient_local": entry.qos.transient_local,
            }
            for entry in itf.VECTOR_TOPICS.values()
        },
    }


def render_text(info: dict[str, Any]) -> str:
    lines = [f"{info['package']} {info['version']} ({info['location']})"]
    for topic, entry in info["topics"].items():
        names = entry["label"].split(",")[1:]
        latched = ", latched" if entry["transient_local"] else ""
        lines.append(
            f"{topic}  [{entry['kind']}, {len(names)} + t, depth {entry['depth']}{latched}]"
        )
        lines.append("    " + ", ".join(names))
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="lpre-info",
        description="Print the lpre_plant version and the vector layout of every bench topic.",
    )
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    args = parser.parse_args(argv)
    info = contract()
    print(json.dumps(info, indent=2) if args.json else render_text(info))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
