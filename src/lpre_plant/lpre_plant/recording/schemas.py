"""Message definitions and type hashes of a recording's schemas, as rosbag2 stores them.

A schema's ``ros2msg`` text is the type's ``.msg`` file followed by the
``.msg`` file of every type it depends on, each after a line of 80 ``=`` and
a ``MSG: pkg/Type`` line; the type hash (``RIHS01_...``) is the one of the
installed type description. Both are read from the message packages' own
files under ``share/``. This module imports no rclpy.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import sys
from functools import cache
from pathlib import Path

from lpre_plant.errors import RecordingError

__all__ = ["message_definition", "type_hash"]

# A field's type at the start of a .msg line ("pkg/Type" in "pkg/Type[] name"); the
# same rule rosbag2 applies to collect a definition's dependencies.
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVE_TYPES = frozenset(
    {
        "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
        "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring",
    }
)  # fmt: skip
_DEFINITION_SEPARATOR = "=" * 80
_MAX_DEFINITION_DEPTH = 50


def _split_msgtype(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split("/")
    if len(parts) == 2 and all(parts):
        return parts[0], "msg", parts[1]
    if len(parts) == 3 and all(parts):
        return parts[0], parts[1], parts[2]
    raise RecordingError(f"message type {msgtype!r} is not 'package/Type' or 'package/msg/Type'")


def _share_dirs(package: str) -> list[Path]:
    """Where the ``share/<package>`` directory of an installed message package may be.

    The AMENT_PREFIX_PATH prefixes (a sourced ROS install), the interpreter's
    prefixes (the ROS wheels put ``share/`` into the venv) and the prefix that
    holds the package's Python module.
    """
    prefixes: list[Path] = [
        Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p
    ]
    prefixes += [Path(sys.prefix), Path(sys.base_prefix)]
    spec = importlib.util.find_spec(package)
    if spec is not None and spec.submodule_search_locations:
        module_dir = Path(next(iter(spec.submodule_search_locations)))
        # <prefix>/lib/pythonX.Y/site-packages/<package>
        if len(module_dir.parents) > 3:
            prefixes.append(module_dir.parents[3])
    seen: list[Path] = []
    for prefix in prefixes:
        share = prefix / "share" / package
        if share not in seen:
            seen.append(share)
    return seen


def _interface_file(package: str, namespace: str, name: str, suffix: str) -> Path:
    tried = []
    for share in _share_dirs(package):
        candidate = share / namespace / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
        tried.append(str(candidate))
    raise RecordingError(
        f"no {suffix} file for {package}/{namespace}/{name}; looked in: {', '.join(tried)}"
    )


def _dependencies(text: str, package: str) -> set[str]:
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        type_name = match.group(1)
        if type_name in _PRIMITIVE_TYPES:
            continue
        found.add(type_name if "/" in type_name else f"{package}/{type_name}")
    return found


@cache
def message_definition(msgtype: str) -> str:
    """The ``ros2msg`` schema text of ``msgtype`` as rosbag2 stores it.

    The type's own ``.msg`` text, then for each type it uses (depth first,
    each once, in sorted order per level) a newline, 80 ``=``, ``MSG:
    pkg/Type`` and that type's text. Raises RecordingError when a ``.msg``
    file is not installed.
    """
    seen: set[str] = set()

    def expand(package: str, namespace: str, name: str, depth: int) -> str:
        if depth <= 0:
            raise RecordingError(f"message definition of {msgtype} nests too deeply")
        text = _interface_file(package, namespace, name, ".msg").read_text(encoding="utf-8")
        parts = [text]
        for dependency in sorted(_dependencies(text, package)):
            if dependency in seen:
                continue
            seen.add(dependency)
            parts.append(f"\n{_DEFINITION_SEPARATOR}\nMSG: {dependency}\n")
            parts.append(expand(*_split_msgtype(dependency), depth - 1))
        return "".join(parts)

    return expand(*_split_msgtype(msgtype), _MAX_DEFINITION_DEPTH)


@cache
def type_hash(msgtype: str) -> str:
    """The ``RIHS01_...`` type description hash of ``msgtype``, from its installed
    type description (``share/<pkg>/msg/<Type>.json``)."""
    package, namespace, name = _split_msgtype(msgtype)
    path = _interface_file(package, namespace, name, ".json")
    full_name = f"{package}/{namespace}/{name}"
    try:
        hashes = json.loads(path.read_text(encoding="utf-8"))["type_hashes"]
        return next(h["hash_string"] for h in hashes if h["type_name"] == full_name)
    except (ValueError, KeyError, TypeError, StopIteration) as err:
        raise RecordingError(f"{path} holds no type hash for {full_name}: {err!r}") from err
