"""Throttling after start-up: a p_CC demand turned into a moving full-state reference.

The preprocessor gives exact equilibria (x_r, u_r) at chosen setpoints; a
throttle profile asks for p_CC_r anywhere in the envelope at any time. Three
small pure pieces join them:

* `ThrottleProfile`: the demanded p_CC_r against time, piecewise linear
  through breakpoints (two breakpoints at one time make a step);
* `ReferenceGrid`: references solved once on a grid of p_CC_r at fixed
  mixture ratios, read back by linear interpolation in p_CC_r or at the
  nearest node;
* `ReferenceSchedule`: a rate limiter on the demand (the setpoint the
  controller is given moves at most `rate_max_per_s`) and the reference at
  the limited setpoint, with a flag saying when the controller should be
  re-linearised (interpolation: once the reference has moved by
  `relinearise_dp` since the last time, and when it comes to rest; switching:
  when the nearest node changes).

    grid = ReferenceGrid.from_solver(build_preprocessor().solve, np.linspace(0.7, 1.2, 11))
    sched = ReferenceSchedule(grid, default_profile())
    ref = sched.update(t)          # every control tick, t increasing
    if ref.relinearise: ctrl.reset(ref.x_r, ref.u_r, ctrl.u_prev)

`run_scheduled` is the in-process closed loop of `closed_loop.run_closed_loop`
with that reference update at each control tick: same objects, same order.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np

from lpre_controller.errors import ControllerError
from lpre_controller.settings import N_U, N_X

__all__ = [
    "ThrottleProfile",
    "ReferenceGrid",
    "ScheduleMode",
    "ScheduledReference",
    "ReferenceSchedule",
    "SetpointLimiter",
    "ScheduleError",
    "ScheduledRun",
    "default_profile",
    "run_scheduled",
]

_I_PCC = 2
_EPS = 1e-12


class ScheduleError(ControllerError):
    """A profile, grid or schedule that cannot be used (a ValueError)."""


@dataclass(frozen=True)
class ThrottleProfile:
    """Demanded p_CC_r (non-dim) against time [s]: linear between breakpoints.

    points: (t_s, p_cc) pairs with non-decreasing times; a repeated time is a
    step (the later value holds from that time on). Before the first and
    after the last breakpoint the end values hold.
    """

    points: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        pts = tuple((float(t), float(p)) for t, p in self.points)
        if len(pts) < 1:
            raise ScheduleError("a throttle profile needs at least one (t_s, p_cc) point")
        if not all(math.isfinite(t) and math.isfinite(p) and p > 0.0 for t, p in pts):
            raise ScheduleError(f"profile points must be finite with p_cc > 0, got {pts}")
        ts = [t for t, _ in pts]
        if any(b < a for a, b in zip(ts, ts[1:], strict=False)):
            raise ScheduleError(f"profile times must not decrease, got {ts}")
        if any(a == b == c for a, b, c in zip(ts, ts[1:], ts[2:], strict=False)):
            raise ScheduleError("at most two profile points may share a time (one step)")
        object.__setattr__(self, "points", pts)

    def demand(self, t: float) -> float:
        """p_CC_r demanded at time t [s]."""
        pts = self.points
        if t < pts[0][0]:
            return pts[0][1]
        value = pts[0][1]
        for (t0, p0), (t1, p1) in zip(pts, pts[1:], strict=False):
            if t < t0:
                break
            if t1 == t0:  # a step: the later value from t0 on
                value = p1
            elif t < t1:
                return p0 + (p1 - p0) * (t - t0) / (t1 - t0)
            else:
                value = p1
        return value

    @property
    def p_range(self) -> tuple[float, float]:
        ps = [p for _, p in self.points]
        return min(ps), max(ps)

    def plateaus(self, min_length_s: float = 0.2) -> list[tuple[float, float, float]]:
        """(t_from, t_to, p_cc) of the constant stretches at least min_length_s long."""
        out = []
        for (t0, p0), (t1, p1) in zip(self.points, self.points[1:], strict=False):
            if p0 == p1 and t1 - t0 >= min_length_s:
                out.append((t0, t1, p0))
        return out


def default_profile() -> ThrottleProfile:
    """1.0 to 3 s (start-up), ramp to 0.7, hold, step to 1.2, hold, step down to 1.0, hold."""
    return ThrottleProfile(((3.0, 1.0), (4.0, 0.7), (5.2, 0.7), (5.2, 1.2), (7.2, 1.2),
                            (7.2, 1.0), (8.6, 1.0)))


@dataclass(frozen=True)
class ReferenceGrid:
    """References (x_r, u_r) at grid values of p_CC_r, all at the same mixture ratios."""

    p_cc: np.ndarray
    x_r: np.ndarray
    u_r: np.ndarray
    mixture_ratios: tuple[float, float, float] = (5.25, 6.0, 1.0)  # MR_PI, MR_CC, MR_GG

    def __post_init__(self) -> None:
        p = np.asarray(self.p_cc, dtype=float).ravel()
        x = np.asarray(self.x_r, dtype=float)
        u = np.asarray(self.u_r, dtype=float)
        if p.size < 1 or np.any(np.diff(p) <= 0.0) or not np.all(np.isfinite(p)):
            raise ScheduleError(f"grid p_CC_r values must be finite and increasing, got {p}")
        if x.shape != (p.size, N_X) or u.shape != (p.size, N_U):
            raise ScheduleError(f"grid of {p.size} points needs x_r ({p.size}, {N_X}) and "
                                f"u_r ({p.size}, {N_U}), got {x.shape} and {u.shape}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
            raise ScheduleError("grid references must be finite")
        for name, v in (("p_cc", p), ("x_r", x), ("u_r", u)):
            v = v.copy()
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    @classmethod
    def from_solver(cls, solve: Callable[[tuple[float, float, float, float]], Any],
                    p_values: Sequence[float] | np.ndarray, mr_pi: float = 5.25,
                    mr_cc: float = 6.0,
                    mr_gg: float = 1.0) -> ReferenceGrid:
        """Solve each setpoint (p, mr_pi, mr_cc, mr_gg) with `solve` (e.g.
        `Preprocessor.solve`, returning an object with x_r and u_r)."""
        ps = sorted(float(p) for p in p_values)
        xs, us = [], []
        for p in ps:
            try:
                ref = solve((p, float(mr_pi), float(mr_cc), float(mr_gg)))
            except ValueError as err:
                raise ScheduleError(f"the grid point p_CC_r = {p:g} has no reference: "
                                    f"{err}") from err
            xs.append(np.asarray(ref.x_r, dtype=float))
            us.append(np.asarray(ref.u_r, dtype=float))
        return cls(np.array(ps), np.array(xs), np.array(us), (mr_pi, mr_cc, mr_gg))

    @property
    def p_range(self) -> tuple[float, float]:
        return float(self.p_cc[0]), float(self.p_cc[-1])

    def _check(self, p: float) -> None:
        lo, hi = self.p_range
        if not lo - _EPS <= p <= hi + _EPS:
            raise ScheduleError(f"p_CC_r = {p:g} lies outside the grid [{lo:g}, {hi:g}]")

    def interpolate(self, p: float) -> tuple[np.ndarray, np.ndarray]:
        """(x_r, u_r) linearly interpolated in p_CC_r (exact at the nodes)."""
        self._check(p)
        if self.p_cc.size == 1:
            return self.x_r[0].copy(), self.u_r[0].copy()
        k = int(np.clip(np.searchsorted(self.p_cc, p, side="right") - 1, 0, self.p_cc.size - 2))
        w = (p - self.p_cc[k]) / (self.p_cc[k + 1] - self.p_cc[k])
        w = float(np.clip(w, 0.0, 1.0))
        x = (1.0 - w) * self.x_r[k] + w * self.x_r[k + 1]
        u = (1.0 - w) * self.u_r[k] + w * self.u_r[k + 1]
        if w in (0.0, 1.0):  # exactly a node: no rounding
            j = k if w == 0.0 else k + 1
            x, u = self.x_r[j].copy(), self.u_r[j].copy()
        return x, u

    def nearest(self, p: float) -> int:
        """Index of the grid node nearest p (the lower one on a tie)."""
        self._check(p)
        return int(np.argmin(np.abs(self.p_cc - p) - 1e-12 * np.arange(self.p_cc.size)[::-1]))


class ScheduleMode(StrEnum):
    INTERPOLATE = "interpolate"  # reference at the limited setpoint, between nodes too
    SWITCH = "switch"  # reference of the node nearest the limited setpoint


@dataclass(frozen=True)
class ScheduledReference:
    """The reference in force at t_s: demand (profile), p_cc_r (rate-limited
    setpoint actually tracked), x_r and u_r, the nearest node and whether the
    controller should be re-linearised now."""

    t_s: float
    demand: float
    p_cc_r: float
    x_r: np.ndarray
    u_r: np.ndarray
    node: int
    relinearise: bool


class SetpointLimiter:
    """The rate-limited p_CC_r setpoint of a profile, and when it has moved enough
    to act on (re-linearise a controller, or publish a new setpoint).

    `update(t)` moves the setpoint towards the profile's demand by at most
    `rate_max_per_s` (t - t_last); `due()` says whether it has moved by
    `relinearise_dp` since the last time it was due, or has come to rest on a
    demand that no longer moves (and the first time). Pure: the in-process
    `ReferenceSchedule` and the graph's throttle node (throttle_node.py) share it.
    """

    def __init__(self, profile: ThrottleProfile, rate_max_per_s: float = 0.5,
                 relinearise_dp: float = 0.01) -> None:
        if not (math.isfinite(rate_max_per_s) and rate_max_per_s > 0.0):
            raise ScheduleError(f"rate_max_per_s must be positive, got {rate_max_per_s}")
        if not (math.isfinite(relinearise_dp) and relinearise_dp > 0.0):
            raise ScheduleError(f"relinearise_dp must be positive, got {relinearise_dp}")
        self.profile = profile
        self.rate_max_per_s = float(rate_max_per_s)
        self.relinearise_dp = float(relinearise_dp)
        self.t: float | None = None
        self.p = float("nan")
        self.demand = float("nan")
        self._p_due = float("nan")
        self._demand_before = float("nan")

    def reset(self, t_s: float, p_cc: float | None = None) -> float:
        """Start at t_s with the setpoint at p_cc (default: the demand at t_s)."""
        self.demand = self.profile.demand(t_s)
        self.p = self.demand if p_cc is None else float(p_cc)
        self.t = float(t_s)
        self._p_due, self._demand_before = float("nan"), float("nan")
        return self.p

    def update(self, t_s: float) -> float:
        """Advance the setpoint to t_s (not before the last update); the new setpoint."""
        if self.t is None:
            return self.reset(t_s)
        if t_s < self.t - _EPS:
            raise ScheduleError(f"time went back: {t_s} after {self.t}")
        self._demand_before = self.demand
        self.demand = self.profile.demand(t_s)
        step = self.rate_max_per_s * (t_s - self.t)
        gap = self.demand - self.p
        # within one step: land on the demand exactly (no rounding residue to chase)
        self.p = self.demand if abs(gap) <= step + 1e-9 else self.p + math.copysign(step, gap)
        self.t = float(t_s)
        return self.p

    def due(self) -> bool:
        """Moved by relinearise_dp since the last due time, or come to rest (see class)."""
        if not math.isfinite(self._p_due):
            due = True
        else:
            moved = abs(self.p - self._p_due)
            # at rest: the setpoint has reached a demand that no longer moves
            at_rest = (abs(self.demand - self.p) <= _EPS
                       and abs(self.demand - self._demand_before) <= _EPS)
            due = moved > 1e-9 and (moved >= self.relinearise_dp - _EPS or at_rest)
        if due:
            self._p_due = self.p
        return due


class ReferenceSchedule:
    """Rate-limited p_CC_r setpoint and its reference from the grid (see module doc)."""

    def __init__(self, grid: ReferenceGrid, profile: ThrottleProfile,
                 rate_max_per_s: float = 0.5, mode: ScheduleMode | str = ScheduleMode.INTERPOLATE,
                 relinearise_dp: float = 0.01) -> None:
        self.limiter = SetpointLimiter(profile, rate_max_per_s, relinearise_dp)
        try:
            self.mode = ScheduleMode(mode)
        except ValueError:
            known = ", ".join(m.value for m in ScheduleMode)
            raise ScheduleError(f"unknown schedule mode {mode!r}; expected {known}") from None
        lo, hi = grid.p_range
        plo, phi = profile.p_range
        if plo < lo - _EPS or phi > hi + _EPS:
            raise ScheduleError(f"the profile asks for p_CC_r in [{plo:g}, {phi:g}], the grid "
                                f"covers [{lo:g}, {hi:g}]")
        self.grid, self.profile = grid, profile
        self._node = -1

    @property
    def rate_max_per_s(self) -> float:
        return self.limiter.rate_max_per_s

    @property
    def relinearise_dp(self) -> float:
        return self.limiter.relinearise_dp

    @property
    def setpoint(self) -> float:
        """The rate-limited p_CC_r of the last update (NaN before the first)."""
        return self.limiter.p

    def reset(self, t_s: float, p_cc: float | None = None) -> ScheduledReference:
        """Start at t_s with the setpoint at p_cc (default: the demand at t_s)."""
        p = self.profile.demand(t_s) if p_cc is None else float(p_cc)
        self.grid._check(p)
        self.limiter.reset(t_s, p)
        self._node = -1
        return self._emit()

    def update(self, t_s: float) -> ScheduledReference:
        """Advance the setpoint to t_s (not before the last update) and give the reference."""
        if self.limiter.t is None:
            return self.reset(t_s)
        self.limiter.update(t_s)
        return self._emit()

    def _emit(self) -> ScheduledReference:
        lim = self.limiter
        p = lim.p
        node = self.grid.nearest(p)
        if self.mode is ScheduleMode.SWITCH:
            x_r, u_r = self.grid.x_r[node].copy(), self.grid.u_r[node].copy()
            p_ref = float(self.grid.p_cc[node])
            relin = node != self._node
        else:
            x_r, u_r = self.grid.interpolate(p)
            p_ref = p
            relin = lim.due()
        if relin:
            self._node = node
        assert lim.t is not None  # set by the reset or update that came before
        return ScheduledReference(t_s=lim.t, demand=float(lim.demand), p_cc_r=p_ref,
                                  x_r=x_r, u_r=u_r, node=node, relinearise=relin)


# --- the loop --------------------------------------------------------------------


@dataclass(frozen=True)
class ScheduledRun:
    """A `ClosedLoopRun`-like record plus, at each control tick, the demand, the
    tracked setpoint, the reference and whether the controller was re-linearised (those
    at the closed-loop control ticks: `closed` marks them among t_ctrl; y: what the
    sensors gave the controller)."""

    config: Any
    t: np.ndarray
    x: np.ndarray
    alpha: np.ndarray
    u: np.ndarray
    t_ctrl: np.ndarray
    u_cmd: np.ndarray
    status: tuple
    outputs: np.ndarray
    demand: np.ndarray
    p_cc_r: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    relinearised: np.ndarray
    wall_s: float
    y: np.ndarray | None = None
    closed: np.ndarray | None = None


def _relinearise(controller: Any, ref: ScheduledReference, keep_integral: bool) -> None:
    """Re-linearise at the new reference, keeping the command in force (and, for a
    controller that takes z0, its integral state when keep_integral)."""
    u_prev = getattr(controller, "u_prev", None)
    if keep_integral and hasattr(controller, "integral_state"):
        try:
            controller.reset(ref.x_r, ref.u_r, u_prev, z0=controller.integral_state)
            return
        except TypeError:  # a controller whose reset takes no z0
            pass
    controller.reset(ref.x_r, ref.u_r, u_prev)


def run_scheduled(controller: Any, schedule: ReferenceSchedule, config: Any,
                  keep_integral: bool = False) -> ScheduledRun:
    """`run_closed_loop` with the reference taken from schedule at every control tick.

    At the first closed-loop tick (the hand-over, or t_start when later) the
    schedule starts at the demand in force and the controller takes over there
    from the sequence's command in force; afterwards the controller is
    re-linearised whenever the schedule says so.
    """
    from lpre_controller.bench.closed_loop import run_closed_loop

    first = schedule.reset(max(config.tick_time(0), config.handover_s))
    refs: list[ScheduledReference] = []

    def before_step(k: int, t: float) -> None:
        ref = schedule.update(t) if refs else first
        if len(refs) > 0 and ref.relinearise:
            _relinearise(controller, ref, keep_integral)
        refs.append(ref)

    run = run_closed_loop(controller, first.x_r, first.u_r, config, before_step)
    return ScheduledRun(
        config=run.config, t=run.t, x=run.x, alpha=run.alpha, u=run.u, t_ctrl=run.t_ctrl,
        u_cmd=run.u_cmd, status=run.status, outputs=run.outputs,
        demand=np.array([r.demand for r in refs]), p_cc_r=np.array([r.p_cc_r for r in refs]),
        x_ref=np.array([r.x_r for r in refs]), u_ref=np.array([r.u_r for r in refs]),
        relinearised=np.array([r.relinearise for r in refs]), wall_s=run.wall_s,
        y=run.y, closed=run.closed,
    )
