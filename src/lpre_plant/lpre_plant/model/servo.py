"""Valve actuators: the internal servo loop that positions each valve (seed paper Sec. 3).

Each valve angle follows its command as a second-order system,
alpha'' = wn^2 (alpha_cmd - alpha) - 2 zeta wn alpha', with the angular
velocity limited to the valve's rate limit and the angle held within its
stroke [0, alpha_max]. Natural frequency, damping and stroke time come from
`shared/reference/engine-data.md` (20-60 rad/s, 0.7-1.0, 0.3-1 s).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lpre_plant.errors import ModelError
from lpre_plant.model.valves import VALVE_SPECS

__all__ = ["ServoParameters", "ValveServo"]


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

    def __init__(self, params: ServoParameters | None = None, alpha0=None) -> None:
        self.params = ServoParameters() if params is None else params
        n = len(VALVE_SPECS)
        self.alpha = np.zeros(n) if alpha0 is None else self._check(alpha0, "alpha0").copy()
        self.rate = np.zeros(n)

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

    def step(self, alpha_cmd, dt: float) -> np.ndarray:
        """Advance by dt [s] holding the command; returns the actual angles [rad]."""
        cmd = np.clip(self._check(alpha_cmd, "alpha_cmd"), 0.0, self.params.alpha_max_rad)
        if not dt > 0.0:
            raise ModelError(f"dt must be > 0 s, got {dt}")
        p = self.params
        wn2 = p.natural_frequency_rad_s**2
        c = 2.0 * p.damping * p.natural_frequency_rad_s
        n = max(1, int(np.ceil(dt / p.substep_s - 1e-9)))
        h = dt / n
        a, r = self.alpha, self.rate
        r_max, a_max = p.rate_max_rad_s, p.alpha_max_rad
        # minimum(maximum()) is np.clip bit for bit, at a third of its cost on
        # 5-vectors (the actuator node runs this 5 times a tick)
        for _ in range(n):  # semi-implicit Euler: velocity first, then position
            r = r + h * (wn2 * (cmd - a) - c * r)
            r = np.minimum(np.maximum(r, -r_max), r_max)
            a = a + h * r
            hit = (a < 0.0) | (a > a_max)
            a = np.minimum(np.maximum(a, 0.0), a_max)
            r = np.where(hit, 0.0, r)
        self.alpha, self.rate = a, r
        return a.copy()
