"""The scripts' shared option types: every bad option is one line and exit 2.

Each function here is an argparse ``type=``: it turns the text of one option
into its value or raises `argparse.ArgumentTypeError` with what was expected
and what came, which `ArgumentParser` prints as one line
``PROG: error: argument --OPT: REASON (see --help)`` before exiting 2. They
live in lpre_plant, the lowest package every script imports, so no script
keeps its own copy. Nothing here touches the disk or imports rclpy.

Seeds are int64 (a ROS integer parameter holds no more); simulation times,
rates and durations are finite; a ROS domain is 0..232 (the ids whose DDS
ports fit the UDP range); a parameters file is a YAML mapping of node names to
``ros__parameters`` mappings, as rclpy reads it.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from lpre_plant.cli.output_folder import check_output_folder
from lpre_plant.errors import OutputFolderError

__all__ = [
    "ArgumentParser",
    "INT64_MAX",
    "INT64_MIN",
    "ROS_DOMAIN_MAX",
    "finite_float",
    "float_above",
    "port_number",
    "int64",
    "nonnegative_float",
    "nonnegative_int",
    "output_folder",
    "positive_float",
    "positive_int",
    "ros_domain_id",
    "ros_params_file",
]

INT64_MIN = -(2**63)
INT64_MAX = 2**63 - 1
#: Highest ROS_DOMAIN_ID on Linux (DDS port mapping; the ROS 2 docs' 0..232).
ROS_DOMAIN_MAX = 232


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser whose errors are one line on stderr and exit 2 (no usage block)."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see --help)", file=sys.stderr, flush=True)
        self.exit(2)


def _bad(what: str, text: str) -> argparse.ArgumentTypeError:
    return argparse.ArgumentTypeError(f"expected {what}, got {text!r}")


def int64(text: str) -> int:
    """An integer that fits a ROS integer parameter (int64)."""
    try:
        value = int(text, 10)
    except ValueError:
        raise _bad("an integer", text) from None
    if not INT64_MIN <= value <= INT64_MAX:
        raise _bad(f"an integer in {INT64_MIN}..{INT64_MAX} (int64)", text)
    return value


def _int_at_least(low: int, text: str) -> int:
    value = int64(text)
    if value < low:
        raise _bad(f"an integer >= {low}", text)
    return value


def positive_int(text: str) -> int:
    """An int64 >= 1."""
    return _int_at_least(1, text)


def nonnegative_int(text: str) -> int:
    """An int64 >= 0."""
    return _int_at_least(0, text)


def finite_float(text: str) -> float:
    """A finite number (no nan, no inf)."""
    try:
        value = float(text)
    except ValueError:
        raise _bad("a number", text) from None
    if not math.isfinite(value):
        raise _bad("a finite number", text)
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = finite_float(text)
    if value <= 0.0:
        raise _bad("a finite number > 0", text)
    return value


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    value = finite_float(text)
    if value < 0.0:
        raise _bad("a finite number >= 0", text)
    return value


def float_above(low: float, unit: str = "") -> Callable[[str], float]:
    """The type of a finite number > low (e.g. an end time after the run's start)."""

    def above(text: str) -> float:
        value = finite_float(text)
        if value <= low:
            raise _bad(f"a finite number > {low:g}{unit}", text)
        return value

    above.__name__ = f"number above {low:g}"
    return above


def ros_domain_id(text: str) -> int:
    """A ROS_DOMAIN_ID: an integer 0..232."""
    try:
        value = int(text, 10)
    except ValueError:
        raise _bad(f"a ROS domain id 0..{ROS_DOMAIN_MAX}", text) from None
    if not 0 <= value <= ROS_DOMAIN_MAX:
        raise _bad(f"a ROS domain id 0..{ROS_DOMAIN_MAX}", text)
    return value


def port_number(text: str) -> int:
    """A TCP port: an integer 1..65535."""
    try:
        value = int(text, 10)
    except ValueError:
        raise _bad("a TCP port 1..65535", text) from None
    if not 1 <= value <= 65535:
        raise _bad("a TCP port 1..65535", text)
    return value


def ros_params_file(text: str) -> str:
    """A ROS 2 parameters file: readable YAML, a mapping of node names (or ``/**``)
    to mappings that hold a ``ros__parameters`` mapping. Returned as given."""
    import yaml

    path = Path(text)
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as err:
        raise argparse.ArgumentTypeError(
            f"cannot read parameters file {text!r}: {getattr(err, 'strerror', None) or err}"
        ) from None
    except yaml.YAMLError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a YAML file") from None
    if not isinstance(doc, dict) or not doc:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a ROS 2 parameters file (expected a mapping of node names)")
    for node, body in doc.items():
        params = body.get("ros__parameters") if isinstance(body, dict) else None
        if not isinstance(params, dict):
            raise argparse.ArgumentTypeError(
                f"{text!r} is not a ROS 2 parameters file: {node!r} has no "
                f"'ros__parameters' mapping")
    return text


def output_folder(text: str) -> Path:
    """An output folder that is, or can be, a writable directory (checked, not created)."""
    path = Path(text)
    try:
        check_output_folder(path)
    except OutputFolderError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return path
