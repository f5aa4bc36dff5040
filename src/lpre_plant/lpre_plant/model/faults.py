"""Faults and disturbances of the plant and the actuators: one run's set, validated.

A `Faults` set is a tuple of typed records, each with its start time; it is
a parameter of the run (`RunConfig.faults`), so every process of the SIL
graph and the in-process runner derive the same faulted plant and servos
from it. Kinds (docs/model.md, "Faults", gives each one's physical meaning
and the source or reason of its bounds):

* `valve_stuck` (valve, t_s): from t_s the valve's angle stays where it is,
  whatever its command (a seized actuator or a jammed valve);
* `servo_degraded` (valve, t_s, bandwidth_factor, rate_factor): from t_s the
  servo's natural frequency and/or its rate limit are scaled by the factors
  in (0, 1] (a weak hydraulic supply, a worn pilot stage);
* `turbine_efficiency_loss` (turbine H, O or both, t_s, magnitude, ramp_s):
  the turbine's efficiency drops by the fraction `magnitude` (blade or
  nozzle damage, a step for ramp_s = 0, else a ramp over ramp_s);
* `pump_head_loss` (pump H or O, t_s, magnitude, ramp_s): the head (and with
  it the torque) coefficients of the pump's map drop by `magnitude` (the
  onset of cavitation);
* `line_blockage` (line VCH, VCO, VGH or VGO, t_s, loss_factor, ramp_s): the
  line's fixed loss coefficient (line, cooling jacket, injector) multiplied by
  loss_factor > 1 (ice or debris in the line, clogged injector elements);
* `gg_ignition_delay` (extra_delay_s): the gas-generator igniter lights that
  much after its command, on top of the engine's own delay.

`Faults.from_mapping` reads a scenario's `faults:` section (a list of
mappings with a `kind`) and refuses unknown kinds or keys, wrong types,
unknown names, negative times and impossible magnitudes with one line
naming the key (`faults[2].magnitude: ...`); `to_mapping` gives it back, so
that from_mapping(to_mapping()) == the set, through JSON too.

The plant's faults are channels of the compiled plant (`plant_channel_gains`):
per channel an onset, a ramp and a gain g, the channel's factor being
1 + g s(t) with s a C1 ramp from 0 at the onset to 1 at onset + ramp; with no
fault g = 0 and the factor is exactly 1.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, ClassVar

import numpy as np

from lpre_plant.errors import ModelError
from lpre_plant.model.scaling import VALVES

__all__ = [
    "FAULT_KINDS",
    "PLANT_FAULT_CHANNELS",
    "BLOCKABLE_LINES",
    "Faults",
    "ValveStuck",
    "ServoDegraded",
    "TurbineEfficiencyLoss",
    "PumpHeadLoss",
    "LineBlockage",
    "GGIgnitionDelay",
    "ServoFaultSchedule",
    "finite_number",
    "nonnegative_time",
]

#: The plant's fault channels, in the order of their run parameters (plant.py).
PLANT_FAULT_CHANNELS = (
    "turbine_efficiency_h", "turbine_efficiency_o", "pump_head_h", "pump_head_o",
    "line_loss_vch", "line_loss_vco", "line_loss_vgh", "line_loss_vgo",
)
#: The feed lines a blockage may sit in (their fixed loss lumps line, jacket, injector).
BLOCKABLE_LINES = ("VCH", "VCO", "VGH", "VGO")
_TURBINES = ("H", "O", "both")
_PUMPS = ("H", "O")

# Bounds of the magnitudes, each with its reason (docs/model.md, "Faults"):
# A turbine efficiency loss is a fraction of the efficiency: 1 (100 %) would be a
# turbine that gives no power at all, which no efficiency can mean.
_TURBINE_LOSS_MAX = 1.0
# A pump head loss scales the single-phase head map (a quadratic in speed and flow).
# That stands for the onset of cavitation (the conventional NPSH3 criterion is a 3 %
# head drop) and the first part of head breakdown; past half the head the pump is in
# full breakdown, the flow two-phase, and no scaled single-phase map means it [est].
_PUMP_LOSS_MAX = 0.5
# A blockage multiplies the line's fixed loss (loss ~ 1/A^2: 100 x is a tenth of the
# flow area left). A closed valve's regularised loss (4 % leakage section,
# Regularisation.section) is ~310-470 x the fixed loss of these lines, the stiffest a
# line gets in the runs the integrator was checked on; 100 stays below it, and more is
# a line shut, i.e. a valve case, not a blockage [est].
_BLOCKAGE_FACTOR_MAX = 100.0
# A GG igniter that lights more than 1 s late lights after the starter has burnt out
# (1.4 s burn from 0.05 s; the GG command at 0.28 s): the turbopumps run down with
# nothing to drive them, no start, so no closed loop to study [est].
_GG_DELAY_MAX_S = 1.0


def _where(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def finite_number(prefix: str, key: str, value: Any) -> float:
    """A finite float, or a one-line ModelError naming the key (`prefix.key`; the key
    alone for an empty prefix). Also the check of lpre_controller's scenario files."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ModelError(f"{_where(prefix, key)}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ModelError(f"{_where(prefix, key)}: expected a finite number, got {value!r}")
    return v


def nonnegative_time(prefix: str, key: str, value: Any) -> float:
    """A finite time >= 0 [s], or a one-line ModelError naming the key."""
    v = finite_number(prefix, key, value)
    if v < 0.0:
        raise ModelError(f"{_where(prefix, key)}: a time must be >= 0 s, got {v}")
    return v


def _name(prefix: str, key: str, value: Any, choices: Sequence[str]) -> str:
    if not isinstance(value, str):
        raise ModelError(f"{_where(prefix, key)}: expected one of {', '.join(choices)}, "
                         f"got {value!r}")
    if value not in choices:
        raise ModelError(f"{_where(prefix, key)}: unknown name {value!r}; expected one of "
                         f"{', '.join(choices)}")
    return value


def _in_open_closed(prefix: str, key: str, value: Any, hi: float, why: str) -> float:
    """A number in (0, hi) (hi excluded), else a one-line error with the reason."""
    v = finite_number(prefix, key, value)
    if not 0.0 < v < hi:
        raise ModelError(f"{_where(prefix, key)}: must be in (0, {hi:g}) ({why}), got {v}")
    return v


@dataclass(frozen=True)
class _Fault:
    """Common part: validation from the fields (`_check`) and the mapping form."""

    KIND: ClassVar[str] = ""

    def __post_init__(self) -> None:
        self._check("")

    def _check(self, prefix: str) -> None:  # pragma: no cover - every kind overrides it
        raise NotImplementedError

    def channels(self) -> tuple[str, ...]:
        """The fault channels this fault occupies (two faults may not share one)."""
        return ()

    def to_mapping(self) -> dict[str, Any]:
        return {"kind": self.KIND, **{f.name: getattr(self, f.name) for f in fields(self)}}


@dataclass(frozen=True)
class ValveStuck(_Fault):
    """From t_s the valve's angle stays where it is, whatever its command."""

    KIND: ClassVar[str] = "valve_stuck"
    valve: str
    t_s: float

    def _check(self, prefix: str) -> None:
        object.__setattr__(self, "valve", _name(prefix, "valve", self.valve, VALVES))
        object.__setattr__(self, "t_s", nonnegative_time(prefix, "t_s", self.t_s))

    def channels(self) -> tuple[str, ...]:
        return (f"stuck_{self.valve}",)


@dataclass(frozen=True)
class ServoDegraded(_Fault):
    """From t_s the valve servo's natural frequency and rate limit are scaled."""

    KIND: ClassVar[str] = "servo_degraded"
    valve: str
    t_s: float
    bandwidth_factor: float = 1.0
    rate_factor: float = 1.0

    def _check(self, prefix: str) -> None:
        object.__setattr__(self, "valve", _name(prefix, "valve", self.valve, VALVES))
        object.__setattr__(self, "t_s", nonnegative_time(prefix, "t_s", self.t_s))
        for key in ("bandwidth_factor", "rate_factor"):
            v = finite_number(prefix, key, getattr(self, key))
            if not 0.0 < v <= 1.0:
                raise ModelError(f"{_where(prefix, key)}: must be in (0, 1] (a degraded servo "
                                 f"is slower, never faster; 0 is a stuck valve), got {v}")
            object.__setattr__(self, key, v)
        if self.bandwidth_factor == 1.0 and self.rate_factor == 1.0:
            raise ModelError(f"{_where(prefix, 'bandwidth_factor')}: a degraded servo needs "
                             "bandwidth_factor or rate_factor below 1 (both are 1: no fault)")

    def channels(self) -> tuple[str, ...]:
        return (f"servo_{self.valve}",)


@dataclass(frozen=True)
class TurbineEfficiencyLoss(_Fault):
    """The turbine's efficiency drops by `magnitude` (a fraction) from t_s, over ramp_s."""

    KIND: ClassVar[str] = "turbine_efficiency_loss"
    turbine: str
    t_s: float
    magnitude: float
    ramp_s: float = 0.0

    def _check(self, prefix: str) -> None:
        object.__setattr__(self, "turbine", _name(prefix, "turbine", self.turbine, _TURBINES))
        object.__setattr__(self, "t_s", nonnegative_time(prefix, "t_s", self.t_s))
        object.__setattr__(self, "magnitude", _in_open_closed(
            prefix, "magnitude", self.magnitude, _TURBINE_LOSS_MAX,
            "a fraction of the efficiency; 1 is a turbine without power"))
        object.__setattr__(self, "ramp_s", nonnegative_time(prefix, "ramp_s", self.ramp_s))

    def channels(self) -> tuple[str, ...]:
        sides = ("h", "o") if self.turbine == "both" else (self.turbine.lower(),)
        return tuple(f"turbine_efficiency_{s}" for s in sides)


@dataclass(frozen=True)
class PumpHeadLoss(_Fault):
    """The pump's head and torque coefficients drop by `magnitude` from t_s, over ramp_s."""

    KIND: ClassVar[str] = "pump_head_loss"
    pump: str
    t_s: float
    magnitude: float
    ramp_s: float = 0.0

    def _check(self, prefix: str) -> None:
        object.__setattr__(self, "pump", _name(prefix, "pump", self.pump, _PUMPS))
        object.__setattr__(self, "t_s", nonnegative_time(prefix, "t_s", self.t_s))
        object.__setattr__(self, "magnitude", _in_open_closed(
            prefix, "magnitude", self.magnitude, _PUMP_LOSS_MAX,
            "a scaled single-phase head map means nothing past half the head: breakdown"))
        object.__setattr__(self, "ramp_s", nonnegative_time(prefix, "ramp_s", self.ramp_s))

    def channels(self) -> tuple[str, ...]:
        return (f"pump_head_{self.pump.lower()}",)


@dataclass(frozen=True)
class LineBlockage(_Fault):
    """The line's fixed loss coefficient is multiplied by loss_factor from t_s, over ramp_s."""

    KIND: ClassVar[str] = "line_blockage"
    line: str
    t_s: float
    loss_factor: float
    ramp_s: float = 0.0

    def _check(self, prefix: str) -> None:
        object.__setattr__(self, "line", _name(prefix, "line", self.line, BLOCKABLE_LINES))
        object.__setattr__(self, "t_s", nonnegative_time(prefix, "t_s", self.t_s))
        v = finite_number(prefix, "loss_factor", self.loss_factor)
        if not 1.0 < v <= _BLOCKAGE_FACTOR_MAX:
            raise ModelError(f"{_where(prefix, 'loss_factor')}: must be in (1, "
                             f"{_BLOCKAGE_FACTOR_MAX:g}] (a blockage only adds loss; past "
                             f"{_BLOCKAGE_FACTOR_MAX:g} the line is shut), got {v}")
        object.__setattr__(self, "loss_factor", v)
        object.__setattr__(self, "ramp_s", nonnegative_time(prefix, "ramp_s", self.ramp_s))

    def channels(self) -> tuple[str, ...]:
        return (f"line_loss_{self.line.lower()}",)


@dataclass(frozen=True)
class GGIgnitionDelay(_Fault):
    """The GG igniter lights extra_delay_s after its command (plus the engine's delay)."""

    KIND: ClassVar[str] = "gg_ignition_delay"
    extra_delay_s: float

    def _check(self, prefix: str) -> None:
        v = finite_number(prefix, "extra_delay_s", self.extra_delay_s)
        if not 0.0 < v <= _GG_DELAY_MAX_S:
            raise ModelError(f"{_where(prefix, 'extra_delay_s')}: must be in (0, "
                             f"{_GG_DELAY_MAX_S:g}] s (later, the starter has burnt out), "
                             f"got {v}")
        object.__setattr__(self, "extra_delay_s", v)

    def channels(self) -> tuple[str, ...]:
        return ("gg_ignition",)


_KINDS: Mapping[str, type[_Fault]] = {
    c.KIND: c for c in (ValveStuck, ServoDegraded, TurbineEfficiencyLoss, PumpHeadLoss,
                        LineBlockage, GGIgnitionDelay)
}
#: The fault kinds a scenario may name.
FAULT_KINDS = tuple(_KINDS)


def _fault_from_mapping(prefix: str, d: Any) -> _Fault:
    if not isinstance(d, Mapping):
        raise ModelError(f"{prefix}: expected a mapping with a kind, got {d!r}")
    kind = d.get("kind")
    if kind is None:
        raise ModelError(f"{prefix}.kind: missing; expected one of {', '.join(FAULT_KINDS)}")
    cls = _KINDS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ModelError(f"{prefix}.kind: unknown fault kind {kind!r}; expected one of "
                         f"{', '.join(FAULT_KINDS)}")
    names = [f.name for f in fields(cls)]
    for key in d:
        if key != "kind" and key not in names:
            raise ModelError(f"{prefix}.{key}: unknown key for a {kind}; expected "
                             f"{', '.join(names)}")
    required = [f.name for f in fields(cls) if f.default is MISSING]
    for key in required:
        if key not in d:
            raise ModelError(f"{prefix}.{key}: missing (a {kind} needs {', '.join(required)})")
    fault = object.__new__(cls)
    for f in fields(cls):
        object.__setattr__(fault, f.name, d[f.name] if f.name in d else f.default)
    fault._check(prefix)
    return fault


@dataclass(frozen=True)
class ServoFaultSchedule:
    """What the valve servos need of a fault set, per valve (VALVES order): when each
    sticks (inf: never), and from when its natural frequency and rate are scaled."""

    stuck_from_s: np.ndarray
    degraded_from_s: np.ndarray
    bandwidth_factor: np.ndarray
    rate_factor: np.ndarray

    @property
    def any(self) -> bool:
        return bool(np.isfinite(self.stuck_from_s).any()
                    or np.isfinite(self.degraded_from_s).any())


@dataclass(frozen=True)
class Faults:
    """The faults of one run (module docstring); empty by default, validated on build.

    At most one fault per channel: one stuck and one degradation per valve, one
    efficiency loss per turbine, one head loss per pump, one blockage per line,
    one GG ignition delay.
    """

    faults: tuple[_Fault, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        items = tuple(self.faults) if isinstance(self.faults, (tuple, list)) else None
        if items is None:
            raise ModelError(f"faults: expected a sequence of fault records, got "
                             f"{self.faults!r}")
        seen: dict[str, int] = {}
        for i, f in enumerate(items):
            if not isinstance(f, _Fault):
                raise ModelError(f"faults[{i}]: expected a fault record, got {f!r}")
            for ch in f.channels():
                if ch in seen:
                    raise ModelError(f"faults[{i}]: a second {f.KIND} on the channel {ch} of "
                                     f"faults[{seen[ch]}]; one fault per channel")
                seen[ch] = i
        object.__setattr__(self, "faults", items)

    def __iter__(self) -> Iterator[_Fault]:
        return iter(self.faults)

    def events(self) -> tuple[tuple[float, str], ...]:
        """(onset time [s], label) of each fault that starts at a time, in time order, for
        the report's event lines; a late GG ignition shows as its igniter's own event."""
        out = []
        for f in self.faults:
            t = getattr(f, "t_s", None)
            if t is None:
                continue
            target = next((str(getattr(f, n)) for n in ("valve", "turbine", "pump", "line")
                           if hasattr(f, n)), "")
            out.append((float(t), f"{f.KIND} {target}".strip()))
        return tuple(sorted(out))

    def __len__(self) -> int:
        return len(self.faults)

    # -- the mapping form (a scenario's `faults:` section, a node parameter) ------------
    @classmethod
    def from_mapping(cls, d: Any) -> Faults:
        """The set of a `faults:` section: None (no fault), one fault mapping, or a list
        of them, each with a `kind` (FAULT_KINDS) and that kind's keys."""
        if d is None:
            return cls()
        if isinstance(d, Mapping):
            d = [d]
        if isinstance(d, (str, bytes)) or not isinstance(d, Sequence):
            raise ModelError(f"faults: expected a list of fault mappings, got {d!r}")
        return cls(tuple(_fault_from_mapping(f"faults[{i}]", item) for i, item in enumerate(d)))

    def to_mapping(self) -> list[dict[str, Any]]:
        """The `faults:` section of this set (from_mapping(to_mapping()) == self)."""
        return [f.to_mapping() for f in self.faults]

    # -- what each part of the engine takes ---------------------------------------------
    def plant_channel_gains(self) -> dict[str, tuple[float, float, float]]:
        """(onset t_s, ramp_s, gain g) of each plant channel with a fault (factor
        1 + g s(t)): g = -magnitude for a loss, loss_factor - 1 for a blockage."""
        out: dict[str, tuple[float, float, float]] = {}
        for f in self.faults:
            if isinstance(f, (TurbineEfficiencyLoss, PumpHeadLoss)):
                for ch in f.channels():
                    out[ch] = (f.t_s, f.ramp_s, -f.magnitude)
            elif isinstance(f, LineBlockage):
                out[f.channels()[0]] = (f.t_s, f.ramp_s, f.loss_factor - 1.0)
        return out

    def servo_schedule(self) -> ServoFaultSchedule:
        n = len(VALVES)
        stuck, deg = np.full(n, math.inf), np.full(n, math.inf)
        bw, rate = np.ones(n), np.ones(n)
        for f in self.faults:
            if isinstance(f, ValveStuck):
                stuck[VALVES.index(f.valve)] = f.t_s
            elif isinstance(f, ServoDegraded):
                i = VALVES.index(f.valve)
                deg[i], bw[i], rate[i] = f.t_s, f.bandwidth_factor, f.rate_factor
        return ServoFaultSchedule(stuck, deg, bw, rate)

    @property
    def gg_extra_delay_s(self) -> float:
        """The GG igniter's extra delay [s] (0 without a gg_ignition_delay)."""
        return sum((f.extra_delay_s for f in self.faults if isinstance(f, GGIgnitionDelay)),
                   0.0)

    def start_times(self) -> tuple[tuple[int, float], ...]:
        """(index, t_s) of the faults that have a start time."""
        return tuple((i, float(getattr(f, "t_s"))) for i, f in enumerate(self.faults)  # noqa: B009
                     if hasattr(f, "t_s"))
