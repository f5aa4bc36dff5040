"""The controllers by name: a registry keyed by an enum, not an if-chain.

`build_controller(kind, settings=None)` returns a ready controller (MPC, PID,
LQR or open loop) on the simplified model f_s of the nominal engine; the
node, the in-process runner and the scripts all build controllers here.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from .errors import ControllerError

__all__ = ["ControllerKind", "build_controller", "settings_class", "default_settings"]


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
                               "lpre_controller.mpc:build_mpc"),
    ControllerKind.PID: _Entry("lpre_controller.settings:PIDSettings",
                               "lpre_controller.pid:build_pid"),
    ControllerKind.LQR: _Entry("lpre_controller.settings:LQRSettings",
                               "lpre_controller.lqr:build_lqr"),
    ControllerKind.OL: _Entry("lpre_controller.settings:OpenLoopSettings",
                              "lpre_controller.open_loop:build_open_loop"),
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


def settings_class(kind: str | ControllerKind) -> type:
    return _load(_REGISTRY[_kind(kind)].settings)


def default_settings(kind: str | ControllerKind) -> Any:
    return settings_class(kind)()


def build_controller(kind: str | ControllerKind, settings: Any | Mapping[str, Any] | None = None,
                     model: Any | None = None) -> Any:
    """A ready controller of `kind` (settings object, dict of overrides, or defaults)."""
    entry = _REGISTRY[_kind(kind)]
    cls = _load(entry.settings)
    if settings is None:
        settings = cls()
    elif isinstance(settings, Mapping):
        settings = cls.from_dict(dict(settings))
    if model is None:
        from lpre_plant.nlss import build_fs

        model = build_fs()
    return _load(entry.builder)(model, settings)
