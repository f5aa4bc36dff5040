"""Scenario files: one YAML file describes one run's set-up, whatever the controller.

A scenario is a seed (the engine's dispersion; negative: the nominal engine),
what the run asks for (an operating point by name, a setpoint, or a throttle
profile), where the start sequence ramps the valves (`start`), the hand-over
and the end of the run, the faults of the plant and the actuators
(`lpre_plant.model.faults.Faults`) and the sensor model
(`lpre_plant.model.sensors.SensorSpec`). Keys (all optional but
`description`):

    description: one line, what the scenario is for (list_scenarios shows it)
    seed: -1                    # int; negative: the nominal engine
    point: nominal              # nominal | minimum | maximum (operating_points.py)
    setpoint: [1.0, 5.25, 6.0, 1.0]   # or: p_CC_r, MR_PI_r, MR_CC_r, MR_GG_r
    throttle:                   # or: a p_CC_r profile at the nominal mixture ratios
      points: [[1.5, 1.0], [2.0, 1.2]]  # (t_s, p_CC_r), as schedule.ThrottleProfile
      rate_max_per_s: 0.5       # the setpoint's rate limit
    start: reference            # reference (the setpoint's u_r) | nominal (u = 1)
    handover_s: 1.5
    t_start_s: 1.5              # default: the hand-over
    t_end_s: 3.0
    faults: [...]               # Faults.from_mapping
    sensors: {...}              # SensorSpec.from_mapping

At most one of point, setpoint and throttle (none: the nominal point).
`load_scenario` reads a library name (`config/scenarios/NAME.yaml`, package
data) or a path, and refuses a file with an unknown key, a wrong type, a time
outside the run or an impossible magnitude with one line
`scenario FILE: key: reason` (ScenarioError) before anything runs.
`Scenario.run_config()` is the RunConfig every process builds the run from.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from lpre_controller.bench.operating_points import (
    NOMINAL_SETPOINT,
    OPERATING_POINTS,
    POINT_NAMES,
    Setpoint4,
)
from lpre_controller.bench.schedule import ScheduleError, ThrottleProfile
from lpre_controller.errors import ScenarioError
from lpre_plant.errors import ModelError
from lpre_plant.model.faults import Faults, ValveStuck, finite_number, nonnegative_time
from lpre_plant.model.run_config import HANDOVER_S, RunConfig
from lpre_plant.model.sensors import SensorSpec
from lpre_plant.model.start_sequence import CONTINUOUS_PHASE_END_S

__all__ = ["Scenario", "load_scenario", "list_scenarios", "library_dir", "scenario_from_mapping",
           "START_MODES", "THROTTLE_RANGE"]

START_MODES = ("reference", "nominal")
#: The p_CC_r a throttle profile may ask for: the preprocessor's envelope (the seed
#: paper's operating range, minimum 0.7 to maximum 1.2, operating_points.py).
THROTTLE_RANGE = (OPERATING_POINTS["minimum"][0], OPERATING_POINTS["maximum"][0])
_KEYS = ("name", "description", "seed", "point", "setpoint", "throttle", "start",
         "handover_s", "t_start_s", "t_end_s", "faults", "sensors")
_THROTTLE_KEYS = ("points", "rate_max_per_s")
# The default rate limit of the setpoint (schedule.SetpointLimiter's default).
_RATE_DEFAULT = 0.5


def library_dir() -> Path:
    """Where the scenario library lives (package data of lpre_controller)."""
    return Path(str(resources.files("lpre_controller") / "config" / "scenarios"))


@dataclass(frozen=True)
class Scenario:
    """One run's controller-independent set-up (module docstring); validated on build."""

    name: str
    description: str
    seed: int = -1
    point: str | None = None
    setpoint: Setpoint4 | None = None
    throttle: ThrottleProfile | None = None
    throttle_rate_max_per_s: float = _RATE_DEFAULT
    start: str = "reference"
    handover_s: float = HANDOVER_S
    t_start_s: float | None = None
    t_end_s: float = CONTINUOUS_PHASE_END_S
    faults: Faults = field(default_factory=Faults)
    sensors: SensorSpec = field(default_factory=SensorSpec)

    def __post_init__(self) -> None:
        def bad(key: str, reason: str) -> ScenarioError:
            return ScenarioError(f"scenario {self.name}: {key}: {reason}")

        given = [k for k in ("point", "setpoint", "throttle") if getattr(self, k) is not None]
        if len(given) > 1:
            raise bad(given[1], f"give one of point, setpoint and throttle, not "
                                f"{' and '.join(given)}")
        if self.point is not None and self.point not in POINT_NAMES:
            raise bad("point", f"unknown operating point {self.point!r}; expected one of "
                               f"{', '.join(POINT_NAMES)}")
        if self.start not in START_MODES:
            raise bad("start", f"expected one of {', '.join(START_MODES)}, got {self.start!r}")
        if not isinstance(self.faults, Faults):
            raise bad("faults", "expected a Faults set")
        if not isinstance(self.sensors, SensorSpec):
            raise bad("sensors", "expected a SensorSpec")
        t_start = self.handover_s if self.t_start_s is None else self.t_start_s
        if not 0.0 <= t_start <= self.handover_s:
            raise bad("t_start_s", f"{t_start} s must lie in [0, handover_s = "
                                   f"{self.handover_s} s]")
        if not self.handover_s < self.t_end_s:
            raise bad("handover_s", f"{self.handover_s} s must be before t_end_s = "
                                    f"{self.t_end_s} s")
        for i, t_s in self.faults.start_times():
            if not 0.0 <= t_s < self.t_end_s:
                raise bad(f"faults[{i}].t_s", f"{t_s} s is outside the run [0, t_end_s = "
                                              f"{self.t_end_s} s)")
        for i, f in enumerate(self.faults):
            if isinstance(f, ValveStuck) and f.t_s < self.handover_s:
                raise bad(f"faults[{i}].t_s", f"a valve stuck at {f.t_s} s, before the "
                          f"hand-over at {self.handover_s} s, freezes it part-way through "
                          "the open-loop start (at 0 s: shut), a failed start, not a "
                          "closed-loop case")
        if self.throttle is not None:
            for j, (t, p) in enumerate(self.throttle.points):
                if not 0.0 <= t <= self.t_end_s:
                    raise bad(f"throttle.points[{j}]", f"t = {t} s is outside the run "
                                                       f"[0, {self.t_end_s} s]")
                lo, hi = THROTTLE_RANGE
                if not lo <= p <= hi:
                    raise bad(f"throttle.points[{j}]", f"p_CC_r = {p} is outside the "
                                                       f"envelope [{lo}, {hi}]")
        try:
            self._config(None)
        except ModelError as err:
            raise ScenarioError(f"scenario {self.name}: {err}") from None

    # -- what the run is ------------------------------------------------------------
    @property
    def window_start_s(self) -> float:
        return self.handover_s if self.t_start_s is None else self.t_start_s

    def target_setpoint(self) -> Setpoint4:
        """The setpoint of the run (a throttle profile's: its demand at the window's
        start, at the nominal mixture ratios)."""
        if self.setpoint is not None:
            return self.setpoint
        if self.throttle is not None:
            return (self.throttle.demand(self.window_start_s), *NOMINAL_SETPOINT[1:])
        return OPERATING_POINTS[self.point or "nominal"]

    def _config(self, start_sections: Sequence[float] | None) -> RunConfig:
        return RunConfig(seed=self.seed, t_start_s=self.window_start_s, t_end_s=self.t_end_s,
                         handover_s=self.handover_s, faults=self.faults, sensors=self.sensors,
                         start_sections=None if start_sections is None
                         else tuple(float(v) for v in start_sections))

    def run_config(self, start_sections: Sequence[float] | np.ndarray | None = None
                   ) -> RunConfig:
        """The RunConfig of this scenario. With start "reference" the start sequence
        ramps the valves to the target setpoint's u_r: given as start_sections, or
        solved here by the preprocessor; with "nominal" to u = 1."""
        if self.start == "nominal":
            return self._config(None)
        if start_sections is None:
            from lpre_controller.bench.campaign import reference_for

            _, u_r = reference_for(self.target_setpoint())
            start_sections = u_r
        return self._config(list(np.asarray(start_sections, dtype=float).ravel()))

    def to_mapping(self) -> dict[str, Any]:
        """The scenario as a mapping (scenario_from_mapping gives it back)."""
        out: dict[str, Any] = {"name": self.name, "description": self.description,
                               "seed": self.seed}
        if self.point is not None:
            out["point"] = self.point
        if self.setpoint is not None:
            out["setpoint"] = list(self.setpoint)
        if self.throttle is not None:
            out["throttle"] = {"points": [list(p) for p in self.throttle.points],
                               "rate_max_per_s": self.throttle_rate_max_per_s}
        out.update(start=self.start, handover_s=self.handover_s, t_end_s=self.t_end_s,
                   faults=self.faults.to_mapping(), sensors=self.sensors.to_mapping())
        if self.t_start_s is not None:
            out["t_start_s"] = self.t_start_s
        return out


# --- reading ---------------------------------------------------------------------

def _number(where: str, key: str, value: Any, *, time: bool = False) -> float:
    """A finite number (a time: also >= 0 s), checked as a fault's are (faults.py), the
    error `scenario WHERE: key: reason`."""
    try:
        return (nonnegative_time if time else finite_number)("", key, value)
    except ModelError as err:
        raise ScenarioError(f"scenario {where}: {err}") from None


def _throttle(where: str, d: Any) -> tuple[ThrottleProfile, float]:
    if not isinstance(d, Mapping):
        raise ScenarioError(f"scenario {where}: throttle: expected a mapping with points "
                            f"and rate_max_per_s, got {d!r}")
    for key in d:
        if key not in _THROTTLE_KEYS:
            raise ScenarioError(f"scenario {where}: throttle.{key}: unknown key; expected "
                                f"{', '.join(_THROTTLE_KEYS)}")
    pts = d.get("points")
    if not isinstance(pts, list) or not pts:
        raise ScenarioError(f"scenario {where}: throttle.points: expected a list of "
                            f"[t_s, p_CC_r] pairs, got {pts!r}")
    pairs = []
    for j, p in enumerate(pts):
        if not isinstance(p, list) or len(p) != 2:
            raise ScenarioError(f"scenario {where}: throttle.points[{j}]: expected a pair "
                                f"[t_s, p_CC_r], got {p!r}")
        pairs.append((_number(where, f"throttle.points[{j}]", p[0], time=True),
                      _number(where, f"throttle.points[{j}]", p[1])))
    rate = _number(where, "throttle.rate_max_per_s", d.get("rate_max_per_s", _RATE_DEFAULT))
    if not rate > 0.0:
        raise ScenarioError(f"scenario {where}: throttle.rate_max_per_s: must be > 0 /s, "
                            f"got {rate}")
    try:
        return ThrottleProfile(tuple(pairs)), rate
    except ScheduleError as err:
        raise ScenarioError(f"scenario {where}: throttle.points: {err}") from None


def scenario_from_mapping(d: Any, where: str = "<mapping>") -> Scenario:
    """The scenario of a parsed YAML document; `where` (the file or name) opens every
    error message."""
    if not isinstance(d, Mapping):
        raise ScenarioError(f"scenario {where}: expected a mapping of keys, got {d!r}")
    for key in d:
        if key not in _KEYS:
            raise ScenarioError(f"scenario {where}: {key}: unknown key; expected one of "
                                f"{', '.join(_KEYS)}")
    name = d.get("name", where)
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"scenario {where}: name: expected a non-empty string, "
                            f"got {name!r}")
    desc = d.get("description")
    if not isinstance(desc, str) or not desc.strip() or "\n" in desc.strip():
        raise ScenarioError(f"scenario {where}: description: expected one line of text, "
                            f"got {desc!r}")
    seed = d.get("seed", -1)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ScenarioError(f"scenario {where}: seed: expected an integer (negative: the "
                            f"nominal engine), got {seed!r}")
    kw: dict[str, Any] = {"name": name, "description": desc.strip(), "seed": seed}
    if "point" in d:
        if not isinstance(d["point"], str):
            raise ScenarioError(f"scenario {where}: point: expected one of "
                                f"{', '.join(POINT_NAMES)}, got {d['point']!r}")
        kw["point"] = d["point"]
    if "setpoint" in d:
        sp = d["setpoint"]
        if not isinstance(sp, list) or len(sp) != 4:
            raise ScenarioError(f"scenario {where}: setpoint: expected 4 numbers [p_CC_r, "
                                f"MR_PI_r, MR_CC_r, MR_GG_r], got {sp!r}")
        vals = tuple(_number(where, f"setpoint[{j}]", v) for j, v in enumerate(sp))
        for j, v in enumerate(vals):
            if not v > 0.0:
                raise ScenarioError(f"scenario {where}: setpoint[{j}]: must be > 0, got {v}")
        kw["setpoint"] = vals
    if "throttle" in d:
        kw["throttle"], kw["throttle_rate_max_per_s"] = _throttle(where, d["throttle"])
    if "start" in d:
        if not isinstance(d["start"], str):
            raise ScenarioError(f"scenario {where}: start: expected one of "
                                f"{', '.join(START_MODES)}, got {d['start']!r}")
        kw["start"] = d["start"]
    for key in ("handover_s", "t_start_s", "t_end_s"):
        if key in d:
            kw[key] = _number(where, key, d[key], time=True)
    try:
        kw["faults"] = Faults.from_mapping(d.get("faults"))
        kw["sensors"] = SensorSpec.from_mapping(d.get("sensors"))
    except ModelError as err:
        raise ScenarioError(f"scenario {where}: {err}") from None
    try:
        return Scenario(**kw)
    except ScenarioError as err:
        # the Scenario names itself; a file is named by its path
        msg = str(err).split(": ", 1)[1]
        raise ScenarioError(f"scenario {where}: {msg}") from None


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A library scenario by name, or the scenario file at a path (.yaml / .yml)."""
    text = str(name_or_path)
    looks_like_path = (isinstance(name_or_path, Path) or text.endswith((".yaml", ".yml"))
                       or "/" in text)
    if looks_like_path:
        path = Path(text)
        where = text
    else:
        path = library_dir() / f"{text}.yaml"
        where = text
        if not path.is_file():
            known = ", ".join(n for n, _ in list_scenarios())
            raise ScenarioError(f"scenario {text}: not in the library; known: {known}")
    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as err:
        raise ScenarioError(f"scenario {where}: cannot be read: {err.strerror or err}") from None
    except yaml.YAMLError as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else "bad YAML"
        raise ScenarioError(f"scenario {where}: not valid YAML: {first}") from None
    if isinstance(doc, Mapping) and "name" not in doc:
        doc = {"name": path.stem, **doc}
    return scenario_from_mapping(doc, where)


def list_scenarios() -> list[tuple[str, str]]:
    """(name, description) of every library scenario, by name."""
    out = []
    for path in sorted(library_dir().glob("*.yaml")):
        try:
            doc = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError):
            doc = None
        desc = doc.get("description", "") if isinstance(doc, Mapping) else ""
        out.append((path.stem, str(desc).strip()))
    return out
