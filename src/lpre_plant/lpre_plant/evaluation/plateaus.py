"""A run whose reference moves (throttling), scored per plateau of constant reference.

Pure numpy, no rclpy. The references in force over a run (`ReferenceHistory`: from
``t_s[k]`` on, ``setpoint[k]``) are cut into segments of constant reference
(`reference_segments`): consecutive references with equal values (to
SAME_REFERENCE_RTOL) are one segment, so a reference re-stamped with the values it had
is the same reference; a reference superseded at its own stamp covers no time and is
dropped; the first reference also covers the analysed time before its stamp (as the
whole-run scoring, which holds one reference over the whole window, does). Segments are
clipped to the analysed window.

A **plateau** is a segment at least MIN_PLATEAU_S long; shorter ones are the steps of a
rate-limited demand moving (a ramp). `plateau_kpis` scores each plateau on its own
samples, ``t_from_s <= t < t_to_s`` (the last segment also takes the run's last
sample), with `kpis.compute_kpis` and the run's window settings:

* settling: the entry into the +-band_pct % band of the plateau's p_CC_r after the
  last exit, **measured from the plateau's start** (None when the plateau ends outside);
* overshoot [%]: past the new p_CC_r in the direction the reference moved to reach
  it (up: max(p_CC - p_CC_r), down: max(p_CC_r - p_CC), over p_CC_r); up for the
  first segment and when p_CC_r did not move (only a mixture ratio did), as for the
  whole run;
* static errors of p_CC and the three mixture ratios over the plateau's last
  final_window_s, the final means;
* the operational limits on the plateau (which ones were violated, the worst excess
  and for how long) and the highest speeds.

A ramp segment is scored by no plateau, but the whole-run KPIs (`scoring.score_run`)
cover every sample of the run, so its limit violations count there.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from lpre_plant.errors import KpiError
from lpre_plant.evaluation.kpis import Kpis, KpiWindow, compute_kpis
from lpre_plant.model.limits import OperationalLimits
from lpre_plant.model.scaling import Scaling

__all__ = [
    "MIN_PLATEAU_S",
    "SAME_REFERENCE_RTOL",
    "SETPOINT_KEYS",
    "PlateauKpis",
    "ReferenceHistory",
    "ReferenceSegment",
    "plateau_kpis",
    "reference_segments",
]

#: Shortest segment of constant reference scored as a plateau [s]. Its static errors
#: take the last final_window_s (0.1 s), so a 0.3 s plateau leaves at least 0.2 s before
#: that window for the transient; a step of the rate-limited ramp lasts publish_dp / rate
#: = 0.01 / (0.5 /s) = 20 ms (up to the 50 ms the reference has lagged its setpoint in
#: the graph, docs/results.md), six times shorter; the default profile's plateaus last
#: 1.0 s to 1.5 s.
MIN_PLATEAU_S = 0.3

#: Two references whose setpoints agree to this (relative, per value) are the same. The
#: preprocessor solves a setpoint to 1e-11 (docs/preprocessor.md), so a re-solved
#: reference of the same demand agrees to far better than this; the smallest move of a
#: throttle demand (publish_dp = 0.01 in p_CC_r) is 1e7 times larger.
SAME_REFERENCE_RTOL = 1e-9

#: The names of a setpoint's values, in DESIGN.md order.
SETPOINT_KEYS = ("p_CC_r", "MR_PI_r", "MR_CC_r", "MR_GG_r")


@dataclass(frozen=True)
class ReferenceHistory:
    """The references in force over a run: setpoint[k] (p_CC_r, MR_PI_r, MR_CC_r,
    MR_GG_r) from t_s[k] [s] on, until t_s[k + 1]; t_s must not decrease."""

    t_s: np.ndarray
    setpoint: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=float)
        sp = np.asarray(self.setpoint, dtype=float)
        if t.ndim != 1 or len(t) == 0 or sp.shape != (len(t), 4):
            raise KpiError(f"a reference history is K times and (K, 4) setpoints, got "
                           f"{t.shape} and {sp.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(sp))):
            raise KpiError("a reference history holds non-finite values")
        if np.any(np.diff(t) < 0.0):
            raise KpiError("the times of a reference history must not decrease")
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "setpoint", sp)


@dataclass(frozen=True)
class ReferenceSegment:
    """One reference in force from t_from_s to t_to_s [s]."""

    t_from_s: float
    t_to_s: float
    setpoint: np.ndarray

    @property
    def duration_s(self) -> float:
        return self.t_to_s - self.t_from_s


def _frozen(d: Mapping[str, Any]) -> Mapping[str, Any]:
    return MappingProxyType(dict(d))


@dataclass(frozen=True)
class PlateauKpis:
    """The KPIs of one plateau (module docstring); `kpis` are those of `compute_kpis` on
    the plateau's samples (absolute times, upward overshoot)."""

    t_from_s: float
    t_to_s: float
    setpoint: Mapping[str, float]
    settling_from_start_s: float | None
    overshoot_pct: float
    overshoot_direction: str
    static_error_pct: Mapping[str, float | None]
    final_mean: Mapping[str, float | None]
    worst_violation: Mapping[str, float]
    time_violated_s: Mapping[str, float]
    max_omega: Mapping[str, float]
    kpis: Kpis = field(repr=False, compare=False)

    @property
    def settled(self) -> bool:
        return self.settling_from_start_s is not None

    @property
    def constraints_held(self) -> bool:
        """True when no limit is violated on the plateau."""
        return not self.worst_violation

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready; the limits as {name: {"worst", "time_s"}} of those violated only."""
        return {
            "t_from_s": self.t_from_s,
            "t_to_s": self.t_to_s,
            "setpoint": dict(self.setpoint),
            "settled": self.settled,
            "settling_from_start_s": self.settling_from_start_s,
            "overshoot_pct": self.overshoot_pct,
            "overshoot_direction": self.overshoot_direction,
            "static_error_pct": dict(self.static_error_pct),
            "final_mean": dict(self.final_mean),
            "constraints_held": self.constraints_held,
            "violated": {name: {"worst": value, "time_s": self.time_violated_s[name]}
                         for name, value in self.worst_violation.items()},
            "max_omega_H": self.max_omega["omega_H"],
            "max_omega_O": self.max_omega["omega_O"],
        }


def reference_segments(history: ReferenceHistory, t_from_s: float, t_to_s: float, *,
                       rtol: float = SAME_REFERENCE_RTOL) -> tuple[ReferenceSegment, ...]:
    """The segments of constant reference of `history` within [t_from_s, t_to_s], in
    time order (module docstring); none when the span is empty."""
    if not (math.isfinite(t_from_s) and math.isfinite(t_to_s)):
        raise KpiError(f"the span of the segments must be finite, got {t_from_s}, {t_to_s}")
    t, sp = history.t_s, history.setpoint
    starts = np.maximum(t, t_from_s)
    starts[0] = t_from_s  # the first reference also covers the time before its stamp
    ends = np.minimum(np.append(t[1:], np.inf), t_to_s)
    segments: list[ReferenceSegment] = []
    for k in np.flatnonzero(ends > starts):
        lo, hi = float(starts[k]), float(ends[k])
        if segments and np.allclose(sp[k], segments[-1].setpoint, rtol=rtol, atol=0.0):
            segments[-1] = replace(segments[-1], t_to_s=hi)
        else:
            segments.append(ReferenceSegment(lo, hi, sp[k].copy()))
    return tuple(segments)


def plateau_kpis(t, x, u, segments: Sequence[ReferenceSegment], scaling: Scaling, *,
                 limits: OperationalLimits, window: KpiWindow | None = None, u_rate=None,
                 min_length_s: float = MIN_PLATEAU_S) -> tuple[PlateauKpis, ...]:
    """The KPIs of each plateau (a segment at least min_length_s long) of a run sampled at
    t (N,) with states x (N, 12), sections u (N, 5) and, when given, their velocities
    u_rate (N, 5) (module docstring). window gives the final window and the settling
    band (its t_start_s is each plateau's start). A plateau with fewer than 2 samples
    cannot be judged and is left out."""
    if not (math.isfinite(min_length_s) and min_length_s > 0.0):
        raise KpiError(f"min_length_s must be a positive finite number, got {min_length_s}")
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    rate = None if u_rate is None else np.asarray(u_rate, dtype=float)
    win = KpiWindow() if window is None else window
    out = []
    for i, seg in enumerate(segments):
        if seg.duration_s < min_length_s:
            continue
        closed = seg.t_to_s >= t[-1]  # the run's last segment takes its last sample
        mask = (t >= seg.t_from_s) & ((t < seg.t_to_s) | (closed & (t <= seg.t_to_s)))
        if mask.sum() < 2:
            continue
        sub = replace(win, t_start_s=seg.t_from_s)
        k = compute_kpis(t[mask], x[mask], u[mask], scaling, seg.setpoint, limits=limits,
                         window=sub, u_rate=None if rate is None else rate[mask])
        p_ref = float(seg.setpoint[0])
        p_prev = float(segments[i - 1].setpoint[0]) if i > 0 else p_ref
        if p_prev > p_ref:
            direction = "down"
            overshoot = max(0.0, float(np.max(p_ref - x[mask, 2]))) / p_ref * 100.0
        else:
            direction, overshoot = "up", k.overshoot_pct
        violated = {n: v for n, v in k.worst_violation.items() if v > 0.0}
        out.append(PlateauKpis(
            t_from_s=seg.t_from_s,
            t_to_s=seg.t_to_s,
            setpoint=_frozen(dict(zip(SETPOINT_KEYS, map(float, seg.setpoint), strict=True))),
            settling_from_start_s=(None if k.settling_time_s is None
                                   else k.settling_time_s - seg.t_from_s),
            overshoot_pct=overshoot,
            overshoot_direction=direction,
            static_error_pct=k.static_error_pct,
            final_mean=k.final_mean,
            worst_violation=_frozen(violated),
            time_violated_s=_frozen({n: k.time_violated_s[n] for n in violated}),
            max_omega=k.max_omega,
            kpis=k,
        ))
    return tuple(out)
