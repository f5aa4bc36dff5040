"""The controllers by name: a registry keyed by an enum, not an if-chain.

`build_controller(kind, settings=None)` returns a ready controller (MPC, PID,
LQR or open loop) on the simplified model f_s of the nominal engine, tuned
by the package's config/controller.yaml (the same file the controller node
loads with --params-file); the node, the in-process runner and the scripts
all build controllers here.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from lpre_controller.errors import ControllerError

__all__ = ["ControllerKind", "build_controller", "settings_class", "tuning_file",
           "load_tuning"]


class ControllerKind(StrEnum):
    MPC = "mpc"
    PID = "pid"
    LQR = "lqr"
    OL = "ol"


@dataclass(frozen=True)
class _Entry:
    settings: str  # "module:Class" of the settings dataclass
    builder: str  # "module:function" (model, settings) -> controller


_REGISTRY: Mapping[ControllerKind, _Entry] = {
    ControllerKind.MPC: _Entry("lpre_controller.settings:MPCSettings",
                               "lpre_controller.mpc.robust_mpc:build_mpc"),
    ControllerKind.PID: _Entry("lpre_controller.settings:PIDSettings",
                               "lpre_controller.baselines.pid:build_pid"),
    ControllerKind.LQR: _Entry("lpre_controller.settings:LQRSettings",
                               "lpre_controller.baselines.lqr:build_lqr"),
    ControllerKind.OL: _Entry("lpre_controller.settings:OpenLoopSettings",
                              "lpre_controller.baselines.open_loop:build_open_loop"),
}


def _load(path: str) -> Any:
    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


def _kind(kind: str | ControllerKind) -> ControllerKind:
    try:
        return ControllerKind(kind)
    except ValueError:
        known = ", ".join(k.value for k in ControllerKind)
        raise ControllerError(f"unknown controller {kind!r}; expected one of {known}") from None


def settings_class(kind: str | ControllerKind) -> type[Any]:
    return _load(_REGISTRY[_kind(kind)].settings)


def tuning_file() -> Path:
    """The package's controller.yaml (ROS parameter file of the controller node)."""
    return Path(str(resources.files("lpre_controller") / "config" / "controller.yaml"))


def load_tuning(kind: str | ControllerKind, path: str | Path | None = None) -> dict[str, Any]:
    """The `kind` section of a controller parameter file (the package's by default)."""
    k = _kind(kind)
    p = tuning_file() if path is None else Path(path)
    try:
        doc = yaml.safe_load(p.read_text())
        section = doc["lpre_controller"]["ros__parameters"].get(k.value, {})
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError) as err:
        raise ControllerError(f"cannot read the {k.value} tuning from {p}: {err}") from err
    if not isinstance(section, dict):
        raise ControllerError(f"{p}: section {k.value} must be a mapping")
    return dict(section)


def build_controller(kind: str | ControllerKind, settings: Any | Mapping[str, Any] | None = None,
                     model: Any | None = None) -> Any:
    """A ready controller of `kind`: settings object, dict of fields, or (None) the
    package's tuning file."""
    entry = _REGISTRY[_kind(kind)]
    cls = _load(entry.settings)
    if settings is None:
        settings = cls.from_dict(load_tuning(kind))
    elif isinstance(settings, Mapping):
        settings = cls.from_dict(dict(settings))
    if model is None:
        from lpre_plant.model.nlss import build_fs

        model = build_fs()
    return _load(entry.builder)(model, settings)
