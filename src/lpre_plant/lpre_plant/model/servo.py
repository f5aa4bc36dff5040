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

import math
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


class _OpeningDelay:
    """One valve's opening delay while it holds the valve on its seat: how long its
    command has asked it to open so far [s]."""

    __slots__ = ("asked_s", "delay_s", "held")

    def __init__(self, delay_s: float) -> None:
        self.asked_s = 0.0
        self.delay_s = delay_s
        self.held = True

    def held_substeps(self, cmd: float, h: float, n: int) -> int:
        """How many of the next n substeps h [s] under command cmd still hold the valve
        on its seat (command 0); they come first. Counts the asking time as the 5-vector
        step did, substep by substep (a substep during which the command has asked for
        the delay already follows the command)."""
        for j in range(n):
            if cmd > 0.0:
                self.asked_s = self.asked_s + h
            if not self.asked_s < self.delay_s:
                self.held = False
                return j
        return n


def _within_stroke(cmd: float, a_max: float) -> float:
    """The command clipped to the stroke [0, a_max] (np.clip's values)."""
    if cmd < 0.0:
        return 0.0
    return a_max if cmd > a_max else cmd


def _advance(a: float, r: float, cmd: float, h: float, m: int, k: float, c: float,
             r_max: float, a_max: float) -> tuple[float, float]:
    """One valve's angle a [rad] and rate r [rad/s] after m substeps h [s] of
    r' = k (cmd - a) - c r (k = wn^2, c = 2 zeta wn) with the rate limit r_max and the
    stroke [0, a_max], the coefficients and the command held over the m substeps.

    Each operation is the one the 5-vector numpy step did, in its order, so the
    result is the same to the bit; on Python floats a loop over the valves costs
    about an eighth of numpy's per-call overhead on 5-vectors (the plant and the
    actuator node step the servos every 1 ms tick). The fault-free and the faulty
    step share it; written out in the fault-free one it would save ~0.7 us of its
    ~7.5 us per 1 ms tick (measured), not worth a second copy of the loop.
    """
    r_min = -r_max
    for _ in range(m):  # semi-implicit Euler: velocity first, then position
        r = r + h * (k * (cmd - a) - c * r)
        if r < r_min:
            r = r_min
        elif r > r_max:
            r = r_max
        a = a + h * r
        if a < 0.0:  # at a stroke end the valve stops there
            a, r = 0.0, 0.0
        elif a > a_max:
            a, r = a_max, 0.0
    return a, r


def _stuck(a: float, h: float, a_max: float) -> tuple[float, float]:
    """`_advance` over any m >= 1 substeps for a stuck valve: its rate is 0 after each
    substep's rate update, so only the angle update a + h * 0 (which turns -0.0 into
    0.0) and the stroke bounds act, and after the first substep they change nothing."""
    a = a + h * 0.0
    if a < 0.0:
        a = 0.0
    elif a > a_max:
        a = a_max
    return a, 0.0


class ValveServo:
    """Five valve servos stepped in time; state: angles and angular velocities."""

    def __init__(self, params: ServoParameters | None = None, alpha0=None,
                 opening_delay_s=None, faults: Faults | None = None) -> None:
        self.params = ServoParameters() if params is None else params
        n = len(VALVE_SPECS)
        # the state as Python floats, which the substep loops work on (`alpha`, `rate`)
        self._a = [0.0] * n if alpha0 is None else self._check(alpha0, "alpha0").tolist()
        self._r = [0.0] * n
        delay = np.zeros(n) if opening_delay_s is None else self._check(
            opening_delay_s, "opening_delay_s")
        if np.any(delay < 0.0):
            raise ModelError(f"opening_delay_s: delays must be >= 0 s, got {delay}")
        self.opening_delay_s = delay.copy()
        # per valve its opening delay (None: no delay); the list None once every
        # delay has acted, so that later steps skip them
        waits = [_OpeningDelay(d) if d > 0.0 else None for d in delay.tolist()]
        self._delay: list[_OpeningDelay | None] | None = waits if any(waits) else None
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

    @property
    def alpha(self) -> np.ndarray:
        """The valve angles [rad] (a new array; `reset` sets them)."""
        return np.array(self._a)

    @property
    def rate(self) -> np.ndarray:
        """The angular velocities [rad/s] (a new array; `reset` sets them)."""
        return np.array(self._r)

    def reset(self, alpha, rate=None) -> None:
        self._a = self._check(alpha, "alpha").tolist()
        self._r = [0.0] * len(self._a) if rate is None else self._check(rate, "rate").tolist()

    def step(self, alpha_cmd, dt: float, t: float | None = None) -> np.ndarray:
        """Advance by dt [s] holding the command, from the servo's clock (or from t [s]
        when given); returns the actual angles [rad]."""
        cmd = self._command(alpha_cmd)
        if not dt > 0.0:
            raise ModelError(f"dt must be > 0 s, got {dt}")
        if t is not None:
            if not np.isfinite(t):
                raise ModelError(f"t must be a finite time [s], got {t!r}")
            self.t = float(t)
        p = self.params
        n = max(1, math.ceil(dt / p.substep_s - 1e-9))
        h = float(dt) / n
        if self._schedule is not None:
            self._step_with_faults(cmd, h, n, self._schedule)
        else:
            # per valve one segment of n substeps at the nominal coefficients, or two
            # while its opening delay holds it: on its seat (command 0), then released
            k = p.natural_frequency_rad_s**2
            c = 2.0 * p.damping * p.natural_frequency_rad_s
            a, r = self._a, self._r
            r_max, a_max = p.rate_max_rad_s.tolist(), p.alpha_max_rad.tolist()
            delay = self._delay
            for i in range(len(a)):
                cmd_i = _within_stroke(cmd[i], a_max[i])
                j = 0
                wait = delay[i] if delay is not None else None
                if wait is not None and wait.held:
                    j = wait.held_substeps(cmd_i, h, n)
                    a[i], r[i] = _advance(a[i], r[i], 0.0, h, j, k, c, r_max[i], a_max[i])
                a[i], r[i] = _advance(a[i], r[i], cmd_i, h, n - j, k, c, r_max[i], a_max[i])
        if self._delay is not None and not any(w is not None and w.held for w in self._delay):
            self._delay = None  # every delay has acted
        self.t += dt
        return np.array(self._a)

    def _command(self, alpha_cmd) -> list[float]:
        """The command as 5 floats, not yet clipped to the strokes; ModelError as
        `_check` for a wrong size or non-finite angles."""
        v = np.asarray(alpha_cmd, dtype=float).ravel()
        cmd = v.tolist()
        if len(cmd) != len(VALVE_SPECS) or not all(map(math.isfinite, cmd)):
            self._check(v, "alpha_cmd")
        return cmd

    def _step_with_faults(self, cmd: list[float], h: float, n: int,
                          sch: ServoFaultSchedule) -> None:
        """`step` with the run's servo faults acting per substep (class docstring): each
        valve's n substeps split into segments where its state (held by its opening
        delay, degraded, stuck) is one, each stepped at its own coefficients."""
        p = self.params
        a, r = self._a, self._r
        r_max, a_max = p.rate_max_rad_s.tolist(), p.alpha_max_rad.tolist()
        degraded_from = sch.degraded_from_s.tolist()
        stuck_from = sch.stuck_from_s.tolist()
        bandwidth, rate_factor = sch.bandwidth_factor.tolist(), sch.rate_factor.tolist()
        ts = [self.t + j * h for j in range(n)]  # each substep's start [s]
        for i in range(len(a)):
            cmd_i = _within_stroke(cmd[i], a_max[i])
            wait = self._delay[i] if self._delay else None
            held = wait.held_substeps(cmd_i, h, n) if wait is not None and wait.held else 0
            states = [(j < held, tj >= degraded_from[i] - _T_TOL_S,
                       tj >= stuck_from[i] - _T_TOL_S) for j, tj in enumerate(ts)]
            j = 0
            while j < n:
                m = 1
                while j + m < n and states[j + m] == states[j]:
                    m += 1
                on_seat, degraded, stuck = states[j]
                if stuck:
                    a[i], r[i] = _stuck(a[i], h, a_max[i])
                else:
                    wn = p.natural_frequency_rad_s * (bandwidth[i] if degraded else 1.0)
                    a[i], r[i] = _advance(a[i], r[i], 0.0 if on_seat else cmd_i, h, m,
                                          wn * wn, 2.0 * p.damping * wn,
                                          r_max[i] * (rate_factor[i] if degraded else 1.0),
                                          a_max[i])
                j += m
