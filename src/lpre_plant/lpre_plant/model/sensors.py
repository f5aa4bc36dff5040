"""The sensor model: what a controller measures of the engine state (issue #15).

The measured vector is the plant's 12-element f_c-ordered state
(`scaling.STATE_NAMES`, `Plant.measured_state()`), non-dimensional by the
nominal equilibrium. Every magnitude below is therefore a fraction of the
channel's nominal value: a transducer accuracy quoted in % of full scale
becomes a fixed fraction of nominal once the full scale is chosen, and that
fraction adds to x directly (0.00375 means 0.375 % of nominal).

Per channel a `SensorSpec` gives

* white noise of standard deviation `sigma` (drawn at every tick);
* a constant `bias`;
* a linear `drift_per_s`, acting from `drift_from_s` on:
  drift(t) = rate (t - drift_from_s) for t >= drift_from_s, else 0;
* `frozen_from_s`: from that time the channel repeats its last output (a
  stuck transducer: nothing says it is wrong);
* `dropped_from_s`: from that time the channel has no reading. NaN cannot
  travel on the topic contract (pack refuses non-finite values), so the
  output holds the last good value and `SensorModel.dropped` says which
  channels are dropped (a receiver may know that a channel is lost);

and for the whole vector a measurement delay `delay_ticks` in plant ticks
(1 ms): the output at tick k is built from the true state of tick k - d, the
first d ticks holding the state of the first tick.

Order within one tick: delay, then bias, drift and noise, then the frozen
and dropped holds (a held channel repeats its last output, noise included).

Determinism. `SensorModel.measure(k, t, x_true)` must be called once per
plant tick, in order (k = k0, k0 + 1, ...; an out-of-order k is refused):
the delay line and the noise stream advance by one tick per call. The noise
comes from numpy's PCG64 seeded by (a fixed tag for the sensor stream, the
run seed, the sensor seed), and all twelve normals are drawn at every call
whatever the spec (a zero sigma multiplies its draw by zero), so the same
run and sensor seeds give bit-identical measurements in every process that
makes the same calls: the plant node of the graph and the in-process runner
alike.

Which channels a real engine measures. Speeds (magnetic pickups on the
turbopump shafts) and the four pressures (transducers on the chamber, the
gas generator and the two turbine inlet manifolds) are "measured". No
sensor sits on the flow through a valve or a hot-gas line: the main flows
come from a turbine flowmeter in the feed line minus the gas-generator
branch, the gas-generator flows from a valve's pressure drop and its
characteristic, the hot-gas flows from a nozzle equation with a
thermocouple temperature. Those are "derived" (`CHANNEL_KIND`) and carry a
larger sigma, with the reason beside each default in `_BENCH_CLASS`.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lpre_plant.errors import ModelError
from lpre_plant.model.scaling import N_X, STATE_NAMES

__all__ = ["SensorSpec", "SensorModel", "CHANNEL_KIND", "SENSOR_STREAM_TAG"]

#: Whether each channel has its own sensor on a real engine ("measured") or is
#: computed from other readings ("derived"); module docstring.
CHANNEL_KIND: Mapping[str, str] = {
    "omega_H": "measured", "omega_O": "measured",
    "p_CC": "measured", "p_GG": "measured", "p_LTH": "measured", "p_VGC": "measured",
    "mdot_LTH": "derived", "mdot_VCH": "derived", "mdot_VCO": "derived",
    "mdot_VGH": "derived", "mdot_VGO": "derived", "mdot_VGC": "derived",
}

# A quoted transducer accuracy (a +- band: non-linearity, hysteresis and
# repeatability together) is taken as one sigma of the white noise. That is
# conservative for the noise, since part of the band is repeatable (a bias),
# which the scenario fields `bias` and `drift_per_s` model on their own.
#
# Pressures: strain-gauge transducers of the Kulite / Honeywell class used on
# engine test stands are specified at 0.1-0.5 % of full scale; 0.25 % FS is
# taken, with a full scale of 1.5 x nominal (the range must hold the p_CC and
# p_GG limits, 1.30 and 1.35, with margin): 0.25 % x 1.5 = 0.375 % of nominal.
_SIGMA_PRESSURE = 0.00375
# Speeds: a magnetic pickup counting shaft teeth gives ~0.1 % of reading
# (frequency measurement; the counting gate sets the resolution).
_SIGMA_SPEED = 0.001
# Main flows (derived): a turbine flowmeter in the feed line reads the pump's
# total flow to 0.5-1 % of reading (0.75 % taken); the valve flow is that
# minus the gas-generator branch (itself derived, 2 % below). LH2: total
# 39.5 kg/s, 0.75 % = 0.30 kg/s, VGH 2 % of 5.9 = 0.12 kg/s, together
# 0.32 kg/s of 33.5 kg/s = 0.95 %, taken 1.0 %. LOX: 0.75 % of 207 = 1.55 kg/s
# with 0.12 kg/s, 1.56 of 201 kg/s = 0.78 %, taken 0.8 %. (Nominal flows:
# docs/model.md, calibration table.)
_SIGMA_VCH = 0.010
_SIGMA_VCO = 0.008
# Gas-generator flows (derived): from the valve's pressure drop and its
# section. VGO drops ~24 bar at nominal (LOX discharge 133.5 bar, p_GG 85 bar,
# loss share 0.5); two transducers (0.25 % FS of 200 and 127.5 bar: 0.50 and
# 0.32 bar) give 0.59 bar, 2.5 % of the drop, 1.2 % of the flow (sqrt law);
# the section from the valve position and its characteristic adds ~1 %:
# 1.6 %, taken 2 % (VGH, with a larger drop, is taken the same).
_SIGMA_GG_FLOW = 0.020
# Hot-gas flows (derived): choked-nozzle relation mdot = Gamma A p / sqrt(R T):
# the pressure (0.375 %) and a thermocouple temperature (~1 %, 0.5 % of the
# flow through the square root) give 0.63 %; R T also depends on MR_GG, itself
# derived from the 2 % flows above (T_GG rises 950 K per unit MR at 970 K),
# and the thermocouple's time constant (0.1-1 s) is not modelled as a lag:
# taken 2 %.
_SIGMA_HOT_GAS = 0.020

_BENCH_CLASS: Mapping[str, float] = {
    "omega_H": _SIGMA_SPEED, "omega_O": _SIGMA_SPEED,
    "p_CC": _SIGMA_PRESSURE, "p_GG": _SIGMA_PRESSURE,
    "p_LTH": _SIGMA_PRESSURE, "p_VGC": _SIGMA_PRESSURE,
    "mdot_LTH": _SIGMA_HOT_GAS, "mdot_VCH": _SIGMA_VCH, "mdot_VCO": _SIGMA_VCO,
    "mdot_VGH": _SIGMA_GG_FLOW, "mdot_VGO": _SIGMA_GG_FLOW, "mdot_VGC": _SIGMA_HOT_GAS,
}

#: First word of the noise stream's seed: keeps it apart from the start-sequence
#: dispersion stream (`draw_dispersion`, default_rng(run seed)) of the same run.
SENSOR_STREAM_TAG = 0x5E5502

# Fault times are compared with this tolerance [s]: tick times t_start + k tick
# carry rounding of ~1e-16 s, far below a tick (1e-3 s).
_T_TOL_S = 1e-9

_PER_CHANNEL = ("sigma", "bias", "drift_per_s", "frozen_from_s", "dropped_from_s")
_KEYS = ("preset", "seed", *_PER_CHANNEL, "drift_from_s", "delay_ticks")
_PRESETS = ("ideal", "bench_class")
_INDEX = {name: i for i, name in enumerate(STATE_NAMES)}


def _number(key: str, value: Any, *, allow_inf: bool = False) -> float:
    """A finite float (or +inf, "never", where allowed), or a one-line ModelError naming key."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ModelError(f"{key}: expected a number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) or (allow_inf and v == math.inf)):
        raise ModelError(f"{key}: expected a finite number, got {value!r}")
    return v


def _integer(key: str, value: Any) -> int:
    """A non-negative integer, or a one-line ModelError naming key."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ModelError(f"{key}: expected an integer, got {value!r}")
    if value < 0:
        raise ModelError(f"{key}: must be >= 0, got {value}")
    return int(value)


def _channels(name: str, values: Any) -> tuple[float, ...]:
    """Twelve per-channel numbers (STATE_NAMES order); fault times may be +inf (never)."""
    key = f"sensors.{name}"
    if isinstance(values, (str, bytes, Mapping)) or not isinstance(values, (Sequence,
                                                                            np.ndarray)):
        raise ModelError(f"{key}: expected {N_X} numbers in STATE_NAMES order, got {values!r}")
    if len(values) != N_X:
        raise ModelError(f"{key}: expected {N_X} numbers, got {len(values)}")
    is_time = name.endswith("_from_s")
    out = tuple(_number(f"{key}.{ch}", v, allow_inf=is_time)
                for ch, v in zip(STATE_NAMES, values, strict=True))
    for ch, v in zip(STATE_NAMES, out, strict=True):
        if name == "sigma" and v < 0.0:
            raise ModelError(f"{key}.{ch}: must be >= 0, got {v}")
        if is_time and v < 0.0:
            raise ModelError(f"{key}.{ch}: a time must be >= 0, got {v}")
    return out


@dataclass(frozen=True)
class SensorSpec:
    """What the sensors do to the true state (module docstring); validated on construction.

    Per-channel fields are 12-tuples in STATE_NAMES order, fractions of the
    channel's nominal value (times in s; `math.inf`: never). The default is
    the ideal sensor. Build scenario cases with `with_channel`, or from a
    scenario's YAML section with `from_mapping`.
    """

    sigma: tuple[float, ...] = (0.0,) * N_X  # white-noise std, fraction of nominal
    bias: tuple[float, ...] = (0.0,) * N_X  # constant offset, fraction of nominal
    drift_per_s: tuple[float, ...] = (0.0,) * N_X  # fraction of nominal per second
    frozen_from_s: tuple[float, ...] = (math.inf,) * N_X  # stuck from this time on
    dropped_from_s: tuple[float, ...] = (math.inf,) * N_X  # lost from this time on
    drift_from_s: float = 0.0  # drifts start here [s] (0: the start of the run)
    delay_ticks: int = 0  # measurement delay [plant ticks of 1 ms]
    seed: int = 0  # sensor seed; the noise stream is (tag, run seed, seed)

    def __post_init__(self) -> None:
        for name in _PER_CHANNEL:
            object.__setattr__(self, name, _channels(name, getattr(self, name)))
        t0 = _number("sensors.drift_from_s", self.drift_from_s)
        if t0 < 0.0:
            raise ModelError(f"sensors.drift_from_s: a time must be >= 0, got {t0}")
        object.__setattr__(self, "drift_from_s", t0)
        object.__setattr__(self, "delay_ticks", _integer("sensors.delay_ticks",
                                                         self.delay_ticks))
        object.__setattr__(self, "seed", _integer("sensors.seed", self.seed))

    # -- presets ----------------------------------------------------------------------
    @classmethod
    def ideal(cls) -> SensorSpec:
        """No noise, bias, drift, fault or delay: `measure` returns x_true bit for bit."""
        return cls()

    @classmethod
    def bench_class(cls, seed: int = 0) -> SensorSpec:
        """White noise only, of the engine-test-bench class (sources in `_BENCH_CLASS`)."""
        return cls(sigma=tuple(_BENCH_CLASS[n] for n in STATE_NAMES), seed=seed)

    @property
    def is_ideal(self) -> bool:
        return (not any(self.sigma) and not any(self.bias) and not any(self.drift_per_s)
                and all(math.isinf(v) for v in self.frozen_from_s + self.dropped_from_s)
                and self.delay_ticks == 0)

    def with_channel(self, field_name: str, channel: str, value: float) -> SensorSpec:
        """A copy with one per-channel value changed, e.g. ("bias", "p_CC", 0.01)."""
        if field_name not in _PER_CHANNEL:
            raise ModelError(f"sensors.{field_name}: not a per-channel field; expected one of "
                             f"{', '.join(_PER_CHANNEL)}")
        if channel not in _INDEX:
            raise ModelError(f"sensors.{field_name}.{channel}: unknown channel; expected one "
                             f"of {', '.join(STATE_NAMES)}")
        vals = list(getattr(self, field_name))
        vals[_INDEX[channel]] = value
        kw = {f: getattr(self, f) for f in self.__dataclass_fields__}
        kw[field_name] = tuple(vals)
        return SensorSpec(**kw)

    # -- mapping (a scenario's `sensors:` section) ------------------------------------
    @classmethod
    def from_mapping(cls, d: Mapping[str, Any] | None) -> SensorSpec:
        """The spec of a `sensors:` section. Keys: preset (ideal | bench_class, the base,
        default ideal), seed, sigma / bias / drift_per_s / frozen_from_s / dropped_from_s
        (mappings channel -> value, overriding the preset per channel), drift_from_s,
        delay_ticks. Unknown keys, wrong types, negative sigmas or times and unknown
        channels raise a one-line ModelError naming the key."""
        if d is None:
            return cls.ideal()
        if not isinstance(d, Mapping):
            raise ModelError(f"sensors: expected a mapping, got {d!r}")
        unknown = [k for k in d if k not in _KEYS]
        if unknown:
            raise ModelError(f"sensors.{unknown[0]}: unknown key; expected one of "
                             f"{', '.join(_KEYS)}")
        preset = d.get("preset", "ideal")
        if preset not in _PRESETS:
            raise ModelError(f"sensors.preset: expected one of {', '.join(_PRESETS)}, "
                             f"got {preset!r}")
        seed = _integer("sensors.seed", d.get("seed", 0))
        base = cls.bench_class(seed) if preset == "bench_class" else cls(seed=seed)
        kw: dict[str, Any] = {f: getattr(base, f) for f in base.__dataclass_fields__}
        for name in _PER_CHANNEL:
            if name not in d:
                continue
            section = d[name]
            if not isinstance(section, Mapping):
                raise ModelError(f"sensors.{name}: expected a mapping channel -> value, "
                                 f"got {section!r}")
            vals = list(kw[name])
            for ch, v in section.items():
                if ch not in _INDEX:
                    raise ModelError(f"sensors.{name}.{ch}: unknown channel; expected one "
                                     f"of {', '.join(STATE_NAMES)}")
                vals[_INDEX[ch]] = _number(f"sensors.{name}.{ch}", v,
                                           allow_inf=name.endswith("_from_s"))
            kw[name] = tuple(vals)
        if "drift_from_s" in d:
            kw["drift_from_s"] = _number("sensors.drift_from_s", d["drift_from_s"])
        if "delay_ticks" in d:
            kw["delay_ticks"] = _integer("sensors.delay_ticks", d["delay_ticks"])
        return cls(**kw)

    def to_mapping(self) -> dict[str, Any]:
        """The `sensors:` section of this spec (from_mapping(to_mapping()) == self).

        sigma lists every channel; bias and drift only non-zero channels, the
        fault times only finite ones."""
        out: dict[str, Any] = {"seed": self.seed,
                               "sigma": dict(zip(STATE_NAMES, self.sigma, strict=True))}
        for name in ("bias", "drift_per_s"):
            vals = {c: v for c, v in zip(STATE_NAMES, getattr(self, name), strict=True) if v}
            if vals:
                out[name] = vals
        for name in ("frozen_from_s", "dropped_from_s"):
            vals = {c: v for c, v in zip(STATE_NAMES, getattr(self, name), strict=True)
                    if math.isfinite(v)}
            if vals:
                out[name] = vals
        out["drift_from_s"] = self.drift_from_s
        out["delay_ticks"] = self.delay_ticks
        return out


@dataclass
class SensorModel:
    """The sensors of one run, stepped once per plant tick (module docstring).

    run_seed is the run's seed (negative: the nominal engine; all negative
    seeds give the same stream).
    """

    spec: SensorSpec = field(default_factory=SensorSpec)
    run_seed: int = -1

    def __post_init__(self) -> None:
        if not isinstance(self.spec, SensorSpec):
            raise ModelError(f"sensors: expected a SensorSpec, got {type(self.spec).__name__}")
        if isinstance(self.run_seed, bool) or not isinstance(self.run_seed, (int, np.integer)):
            raise ModelError(f"seed: expected an integer (negative: nominal), got "
                             f"{self.run_seed!r}")
        s = self.spec
        self._sigma = np.array(s.sigma)
        self._bias = np.array(s.bias)
        self._drift = np.array(s.drift_per_s)
        self._frozen_from = np.array(s.frozen_from_s)
        self._dropped_from = np.array(s.dropped_from_s)
        self._ideal = s.is_ideal
        self.reset()

    def reset(self) -> None:
        """Back to before the first tick: the noise stream restarts, the delay line empties."""
        run_word = int(self.run_seed) + 1 if self.run_seed >= 0 else 0
        seq = np.random.SeedSequence([SENSOR_STREAM_TAG, run_word, self.spec.seed])
        self._rng = np.random.Generator(np.random.PCG64(seq))
        self._line: deque[np.ndarray] = deque(maxlen=self.spec.delay_ticks + 1)
        self._next_k: int | None = None
        self._last = np.zeros(N_X)
        self._dropped = np.zeros(N_X, dtype=bool)
        self._frozen = np.zeros(N_X, dtype=bool)

    @property
    def dropped(self) -> np.ndarray:
        """Channels without a reading at the last tick (their output is the last good one)."""
        return self._dropped.copy()

    @property
    def frozen(self) -> np.ndarray:
        """Channels stuck at the last tick (the simulation knows; a receiver would not)."""
        return self._frozen.copy()

    def measure(self, k: int, t: float, x_true: Any) -> np.ndarray:
        """The measured state at tick k (time t [s]) from the true state x_true (12,).

        Call once per tick, in order: k must follow the previous call's k by one
        (the first call sets k0)."""
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
            raise ModelError(f"sensors: tick index k must be an integer, got {k!r}")
        if self._next_k is not None and k != self._next_k:
            raise ModelError(f"sensors: tick {k} out of order, expected {self._next_k} "
                             "(measure is called once per tick, in order)")
        x = np.asarray(x_true, dtype=float)
        if x.shape != (N_X,) or not np.all(np.isfinite(x)):
            raise ModelError(f"sensors: x_true must be {N_X} finite numbers, got {x_true!r}")
        first = self._next_k is None
        self._next_k = int(k) + 1
        if first:
            self._line.extend(x.copy() for _ in range(self.spec.delay_ticks + 1))
        else:
            self._line.append(x.copy())
        noise = self._rng.standard_normal(N_X)  # drawn every tick: the stream stays aligned
        if self._ideal:
            return x.copy()
        y = self._line[0] + self._bias + noise * self._sigma
        if t >= self.spec.drift_from_s - _T_TOL_S:
            y = y + self._drift * max(t - self.spec.drift_from_s, 0.0)
        self._frozen = t >= self._frozen_from - _T_TOL_S
        self._dropped = t >= self._dropped_from - _T_TOL_S
        held = self._frozen | self._dropped
        if not first:
            y = np.where(held, self._last, y)
        self._last = y
        return y.copy()
