"""The controllers by name: a registry keyed by an enum, not an if-chain.

`build_controller(kind, values=None, *, estimator="none", sensors=None)`
returns a ready controller (MPC, PID, LQR or open loop) on the simplified
model f_s of the nominal engine, tuned by the package's config/controller.yaml
(the same file the controller node loads with --params-file); the node, the
in-process runner and the scripts all build controllers here. With estimator
"kalman" the controller is fed a steady-state Kalman estimate instead of the
measurement (`estimation.with_estimator`), its measurement noise the sigmas
of the run's sensors (`lpre_plant.model.sensors.SensorSpec`; ideal when None).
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


def build_controller(kind: str | ControllerKind, values: Any | Mapping[str, Any] | None = None,
                     *, estimator: str = "none", sensors: Any | None = None,
                     model: Any | None = None) -> Any:
    """A ready controller of `kind`: values a settings object, a dict of fields, or
    (None) the package's tuning file; estimator "none" (fed the measurement) or
    "kalman" (`estimation.with_estimator`, R from sensors.sigma: a SensorSpec, ideal
    when None); model: the controller's model (default f_s of the nominal engine)."""
    from lpre_controller.estimation import parse_estimator, with_estimator

    entry = _REGISTRY[_kind(kind)]
    how = parse_estimator(estimator)  # a bad name fails before anything is built
    sigma = _sensor_sigma(sensors)
    cls = _load(entry.settings)
    if values is None:
        values = cls.from_dict(load_tuning(kind))
    elif isinstance(values, Mapping):
        values = cls.from_dict(dict(values))
    if model is None:
        from lpre_plant.model.nlss import build_fs

        model = build_fs()
    return with_estimator(_load(entry.builder)(model, values), how, sigma)


def _sensor_sigma(sensors: Any | None) -> tuple[float, ...]:
    """The white-noise sigmas of a SensorSpec (zeros for None: ideal sensors)."""
    from lpre_plant.model.sensors import SensorSpec

    spec = SensorSpec.ideal() if sensors is None else sensors
    if not isinstance(spec, SensorSpec):
        raise ControllerError(f"sensors: expected a SensorSpec (SensorSpec.from_mapping), "
                              f"got {type(spec).__name__}")
    return spec.sigma
