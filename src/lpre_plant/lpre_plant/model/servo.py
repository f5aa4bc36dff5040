"""Valve actuators: the internal servo loop that positions each valve (seed paper Sec. 3).

Each valve angle follows its command as a second-order system,
alpha'' = wn^2 (alpha_cmd - alpha) - 2 zeta wn alpha', with the angular
velocity limited to the valve's rate limit and the angle held within its
stroke [0, alpha_max]. Natural frequency, damping and stroke time come from
`shared/reference/engine-data.md` (20-60 rad/s, 0.7-1.0, 0.3-1 s).

A valve may also have an opening delay (a seed's dispersion: breakaway from
the seat and the pilot stage filling before the first motion): from the first
instant its command asks it to open, it stays on its seat for that long, then
follows its command as above. The delay acts once; later commands are
followed at once.

Faults (faults.py, a run's `Faults`): a stuck valve keeps its angle from its
t_s on, whatever its command (rate 0); a degraded servo has its natural
frequency and/or rate limit scaled from its t_s on. The servo keeps its own
clock `t` [s] (0 at construction, advanced by each step; `step(..., t=...)`
sets it), and a fault acts from the first substep that starts at or after
its t_s. Without faults the servo is stepped exactly as before.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lpre_plant.errors import ModelError
from lpre_plant.model.faults import Faults, ServoFaultSchedule
from lpre_plant.model.valves import VALVE_SPECS

__all__ = ["ServoParameters", "ValveServo"]

# Fault times are compared with this tolerance [s]: a clock advanced by 1 ms ticks
# carries rounding of ~1e-13 s over a run, far below a substep (2e-4 s).
_T_TOL_S = 1e-9


@dataclass(frozen=True)
class ServoParameters:
    """Second-order servo of the five valves (SI units)."""

    natural_frequency_rad_s: float = 40.0  # engine-data: 20-60 rad/s
    damping: float = 0.8  # engine-data: 0.7-1.0
    # Rate limits [rad/s]: full stroke (90 deg) in the valve's stroke time.
    rate_max_rad_s: np.ndarray = field(
        default_factory=lambda: np.array([v.alpha_rate_max_rad_s for v in VALVE_SPECS])
    )
    alpha_max_rad: np.ndarray = field(
        default_factory=lambda: np.array([v.alpha_max_rad for v in VALVE_SPECS])
    )
    # Internal integration step [s]: wn * dt = 0.008, accurate and stable.
    substep_s: float = 2e-4

    def __post_init__(self) -> None:
        if not self.natural_frequency_rad_s > 0.0:
            raise ModelError(
                f"natural frequency must be > 0 rad/s, got {self.natural_frequency_rad_s}"
            )
        if not self.damping > 0.0:
            raise ModelError(f"damping must be > 0, got {self.damping}")
        for name in ("rate_max_rad_s", "alpha_max_rad"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (len(VALVE_SPECS),) or np.any(v <= 0.0):
                raise ModelError(f"{name} must be 5 positive values, got {v}")
            object.__setattr__(self, name, v)
        if not 0.0 < self.substep_s <= 1e-3:
            raise ModelError(f"substep_s must be in (0, 1e-3] s, got {self.substep_s}")


class ValveServo:
    """Five valve servos stepped in time; state: angles and angular velocities."""

    def __init__(self, params: ServoParameters | None = None, alpha0=None,
                 opening_delay_s=None, faults: Faults | None = None) -> None:
        self.params = ServoParameters() if params is None else params
        n = len(VALVE_SPECS)
        self.alpha = np.zeros(n) if alpha0 is None else self._check(alpha0, "alpha0").copy()
        self.rate = np.zeros(n)
        delay = np.zeros(n) if opening_delay_s is None else self._check(
            opening_delay_s, "opening_delay_s")
        if np.any(delay < 0.0):
            raise ModelError(f"opening_delay_s: delays must be >= 0 s, got {delay}")
        self.opening_delay_s = delay.copy()
        self._asked_s = np.zeros(n)  # how long each command has asked to open [s]
        self._held = delay > 0.0  # valves still on their seat, waiting out their delay
        if faults is not None and not isinstance(faults, Faults):
            raise ModelError(f"faults must be a Faults set, got {type(faults).__name__}")
        self.faults = Faults() if faults is None else faults
        schedule = self.faults.servo_schedule()
        self._schedule: ServoFaultSchedule | None = schedule if schedule.any else None
        self.t = 0.0  # the servo's clock [s]: when its faults act

    @staticmethod
    def _check(v, what: str) -> np.ndarray:
        v = np.asarray(v, dtype=float).ravel()
        if v.shape != (len(VALVE_SPECS),):
            raise ModelError(f"{what}: expected 5 valve angles, got {v.size}")
        if not np.all(np.isfinite(v)):
            raise ModelError(f"{what}: angles must be finite, got {v}")
        return v

    def reset(self, alpha, rate=None) -> None:
        self.alpha = self._check(alpha, "alpha").copy()
        self.rate = np.zeros_like(self.alpha) if rate is None else self._check(rate, "rate").copy()

    def step(self, alpha_cmd, dt: float, t: float | None = None) -> np.ndarray:
        """Advance by dt [s] holding the command, from the servo's clock (or from t [s]
        when given); returns the actual angles [rad]."""
        cmd = np.clip(self._check(alpha_cmd, "alpha_cmd"), 0.0, self.params.alpha_max_rad)
        if not dt > 0.0:
            raise ModelError(f"dt must be > 0 s, got {dt}")
        if t is not None:
            if not np.isfinite(t):
                raise ModelError(f"t must be a finite time [s], got {t!r}")
            self.t = float(t)
        if self._schedule is not None:
            return self._step_with_faults(cmd, dt, self._schedule)
        p = self.params
        wn2 = p.natural_frequency_rad_s**2
        c = 2.0 * p.damping * p.natural_frequency_rad_s
        n = max(1, int(np.ceil(dt / p.substep_s - 1e-9)))
        h = dt / n
        a, r = self.alpha, self.rate
        r_max, a_max = p.rate_max_rad_s, p.alpha_max_rad
        # minimum(maximum()) is np.clip bit for bit, at a third of its cost on
        # 5-vectors (the actuator node runs this 5 times a tick)
        held = self._held.any()
        for _ in range(n):  # semi-implicit Euler: velocity first, then position
            c_eff = self._after_delay(cmd, h) if held else cmd
            r = r + h * (wn2 * (c_eff - a) - c * r)
            r = np.minimum(np.maximum(r, -r_max), r_max)
            a = a + h * r
            hit = (a < 0.0) | (a > a_max)
            a = np.minimum(np.maximum(a, 0.0), a_max)
            r = np.where(hit, 0.0, r)
        self.alpha, self.rate = a, r
        self.t += dt
        return a.copy()

    def _step_with_faults(self, cmd: np.ndarray, dt: float,
                          sch: ServoFaultSchedule) -> np.ndarray:
        """`step` with the run's servo faults acting per substep (class docstring)."""
        p = self.params
        n = max(1, int(np.ceil(dt / p.substep_s - 1e-9)))
        h = dt / n
        a, r = self.alpha, self.rate
        a_max = p.alpha_max_rad
        held = self._held.any()
        for i in range(n):
            ts = self.t + i * h
            degraded = ts >= sch.degraded_from_s - _T_TOL_S
            stuck = ts >= sch.stuck_from_s - _T_TOL_S
            wn = p.natural_frequency_rad_s * np.where(degraded, sch.bandwidth_factor, 1.0)
            r_max = p.rate_max_rad_s * np.where(degraded, sch.rate_factor, 1.0)
            c_eff = self._after_delay(cmd, h) if held else cmd
            r = r + h * (wn * wn * (c_eff - a) - 2.0 * p.damping * wn * r)
            r = np.minimum(np.maximum(r, -r_max), r_max)
            r = np.where(stuck, 0.0, r)
            a = a + h * r
            hit = (a < 0.0) | (a > a_max)
            a = np.minimum(np.maximum(a, 0.0), a_max)
            r = np.where(hit, 0.0, r)
        self.alpha, self.rate = a, r
        self.t += dt
        return a.copy()

    def _after_delay(self, cmd: np.ndarray, h: float) -> np.ndarray:
        """The command the servo follows over the next substep h: a valve still held by
        its opening delay is kept on its seat (0) until its command has asked it to
        open for the delay; then it is released for good."""
        self._asked_s = self._asked_s + np.where(self._held & (cmd > 0.0), h, 0.0)
        self._held = self._held & (self._asked_s < self.opening_delay_s)
        return np.where(self._held, 0.0, cmd)
