"""Key performance indicators of a start-up run (seed paper Sec. 4, Table 1).

Pure numpy, no rclpy: `compute_kpis` works on arrays sampled at one time base;
recordings and in-process runs reach it through the one scoring path,
`lpre_plant.evaluation.scoring.score_run`. The definitions
below are the ones written out in docs/results.md; all times are absolute,
in seconds since the start command, like the paper's Table 1.

* settling time (99 %): the time after which p_CC stays within
  +-band_pct % of p_CC_r (a band of 1 % of the reference value) up to the
  end of the run; None when the last sample is outside the band.
* overshoot [%]: max(p_CC - p_CC_r) / p_CC_r * 100 over the analysed window,
  0 when p_CC never exceeds its reference.
* constraints verification [s]: the time after which every operational
  limit (`limits.evaluate_limits`) holds up to the end; None when a limit is
  violated at the last sample.
* static errors [%] of p_CC, MR_CC, MR_GG, MR_PI: |time mean over the final
  window - reference| / reference * 100.

Every KPI is computed over the analysed window [t_start_s, end] (the
continuous phase starts at 1.5 s; a record that starts later is analysed
from its first sample). Crossing times (settling, verification) are
interpolated linearly between the last sample outside and the first sample
inside, so their resolution is a fraction of the sampling period for a
smooth signal and at worst one period for a step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from lpre_plant.errors import KpiError
from lpre_plant.model.limits import OperationalLimits, evaluate_limits, nominal_limits
from lpre_plant.model.scaling import N_U, N_X, Scaling

__all__ = [
    "CONTINUOUS_PHASE_START_S",
    "STATIC_ERROR_KEYS",
    "KpiWindow",
    "Kpis",
    "compute_kpis",
    "settling_time",
    "verification_time",
]

#: Start of the continuous, controllable phase of the start-up [s] (seed Sec. 4).
CONTINUOUS_PHASE_START_S = 1.5

#: Keys of `Kpis.static_error_pct`, the tracked variables of the paper's Table 1.
STATIC_ERROR_KEYS = ("p_CC", "MR_CC", "MR_GG", "MR_PI")

_I_WH, _I_WO, _I_PCC = 0, 1, 2


@dataclass(frozen=True)
class KpiWindow:
    """Where and how the KPIs look at a run.

    t_start_s: start of the analysed window [s since start command].
    final_window_s: length of the final window of the static errors [s].
    settling_band_pct: half-width of the settling band [% of the reference].
    """

    t_start_s: float = CONTINUOUS_PHASE_START_S
    final_window_s: float = 0.1
    settling_band_pct: float = 1.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.t_start_s):
            raise KpiError(f"t_start_s must be finite, got {self.t_start_s}")
        for name in ("final_window_s", "settling_band_pct"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise KpiError(f"{name} must be a positive finite number, got {value}")


def _frozen(d: Mapping[str, Any]) -> Mapping[str, Any]:
    return MappingProxyType(dict(d))


@dataclass(frozen=True)
class Kpis:
    """The KPIs of one run; see the module docstring and docs/results.md.

    Times in s since the start command, percentages in %, speeds and p_CC
    non-dimensional (by the nominal equilibrium), mixture ratios plain.
    """

    settling_time_s: float | None
    overshoot_pct: float
    constraints_verified_s: float | None
    static_error_pct: Mapping[str, float | None]
    # extras
    settling_time_final_value_s: float | None
    iae_p_cc_s: float
    max_omega: Mapping[str, float]
    final_mean: Mapping[str, float | None]
    worst_violation: Mapping[str, float]
    time_violated_s: Mapping[str, float]
    setpoint: Mapping[str, float]
    window: KpiWindow
    t_first_s: float
    t_end_s: float
    constraints_always_held: bool

    @property
    def settled(self) -> bool:
        """True when p_CC ends inside its settling band."""
        return self.settling_time_s is not None

    @property
    def constraints_hold_at_end(self) -> bool:
        """True when every operational limit holds at the last sample."""
        return self.constraints_verified_s is not None

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready dict: the DESIGN.md keys of kpis.json first, then the extras.

        Undefined values (never settled, violated at the end, MR undefined) are
        None, so json.dump writes null.
        """
        return {
            "settling_time_s": self.settling_time_s,
            "overshoot_pct": self.overshoot_pct,
            "constraints_verified_s": self.constraints_verified_s,
            "static_error_pct": dict(self.static_error_pct),
            "settled": self.settled,
            "constraints_hold_at_end": self.constraints_hold_at_end,
            "constraints_always_held": self.constraints_always_held,
            "settling_time_final_value_s": self.settling_time_final_value_s,
            "iae_p_CC_s": self.iae_p_cc_s,
            "max_omega_H": self.max_omega["omega_H"],
            "max_omega_O": self.max_omega["omega_O"],
            "final_mean": dict(self.final_mean),
            "worst_violation": dict(self.worst_violation),
            "time_violated_s": dict(self.time_violated_s),
            "setpoint": dict(self.setpoint),
            "window": {
                "t_start_s": self.t_first_s,
                "t_end_s": self.t_end_s,
                "final_window_s": self.window.final_window_s,
                "settling_band_pct": self.window.settling_band_pct,
            },
        }


# --- single indicators ---------------------------------------------------------


def _crossing(t0: float, t1: float, a0: float, a1: float) -> float:
    """Time in [t0, t1] where a linear a(t) from a0 (< 0) reaches 0 at a1 (>= 0)."""
    if not (math.isfinite(a0) and math.isfinite(a1)) or a1 <= a0:
        return t1
    return t0 + (t1 - t0) * (-a0) / (a1 - a0)


def settling_time(t: np.ndarray, y: np.ndarray, reference: float, band: float) -> float | None:
    """First time after which |y - reference| <= band holds to the last sample [s].

    t (N,) strictly increasing [s]; y (N,); band > 0 in y's unit. Returns t[0]
    when y is inside from the first sample, None when the last sample is
    outside, else the linearly interpolated entry into the band after the last
    sample outside it.
    """
    margin = band - np.abs(np.asarray(y, dtype=float) - reference)
    return _last_entry(np.asarray(t, dtype=float), margin[:, None])


def verification_time(t: np.ndarray, margin: np.ndarray) -> float | None:
    """First time after which every margin is >= 0 to the last sample [s].

    margin (N, K): signed distance of K quantities to their bounds (negative
    when violated, e.g. `LimitReport.margin`). Returns t[0] when nothing is
    ever violated, None when something is violated at the last sample.
    """
    return _last_entry(np.asarray(t, dtype=float), np.asarray(margin, dtype=float))


def _last_entry(t: np.ndarray, margin: np.ndarray) -> float | None:
    """Entry time into {every margin >= 0} after its last exit; None if it ends outside.

    Between the last bad sample k and sample k+1 each margin still negative
    at k is interpolated linearly to its zero; the latest of those zeros
    counts (a non-finite margin counts as reaching zero at t[k+1]).
    """
    bad = ~np.all(margin >= 0.0, axis=1)
    if not bad.any():
        return float(t[0])
    if bad[-1]:
        return None
    k = int(np.flatnonzero(bad)[-1])
    with np.errstate(invalid="ignore"):
        crossings = [
            _crossing(t[k], t[k + 1], float(margin[k, j]), float(margin[k + 1, j]))
            for j in np.flatnonzero(~(margin[k] >= 0.0))
        ]
    return float(max(crossings))


def _time_mean(t: np.ndarray, y: np.ndarray) -> float:
    """Time-weighted (trapezoidal) mean of y over t; the value itself for one sample."""
    if len(t) == 1:
        return float(y[0])
    return float(np.trapezoid(y, t) / (t[-1] - t[0]))


# --- input checks --------------------------------------------------------------


def _as_trajectory(t, x, u, u_rate) -> tuple[np.ndarray, ...]:
    try:
        t = np.asarray(t, dtype=float)
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        u_rate = None if u_rate is None else np.asarray(u_rate, dtype=float)
    except (TypeError, ValueError) as err:
        raise KpiError(f"trajectory arrays must be numeric: {err}") from err
    if t.ndim != 1 or len(t) < 2:
        raise KpiError(f"t must be a 1-D array of at least 2 samples, got shape {t.shape}")
    n = len(t)
    expected = {"x": (x, (n, N_X)), "u": (u, (n, N_U))}
    if u_rate is not None:
        expected["u_rate"] = (u_rate, (n, N_U))
    for name, (arr, shape) in expected.items():
        if arr.shape != shape:
            raise KpiError(f"{name} must have shape {shape} to match t, got {arr.shape}")
    for name, arr in (("t", t), *((k, v[0]) for k, v in expected.items())):
        if not np.all(np.isfinite(arr)):
            raise KpiError(f"{name} holds non-finite values (NaN or inf)")
    if np.any(np.diff(t) <= 0.0):
        k = int(np.flatnonzero(np.diff(t) <= 0.0)[0])
        raise KpiError(f"t must strictly increase; t[{k}] = {t[k]} >= t[{k + 1}] = {t[k + 1]}")
    return t, x, u, u_rate


def _as_setpoint(setpoint) -> np.ndarray:
    try:
        sp = np.asarray(setpoint, dtype=float).reshape(-1)
    except (TypeError, ValueError) as err:
        raise KpiError(f"setpoint must be 4 numbers, got {setpoint!r}") from err
    if sp.shape != (4,):
        raise KpiError(
            f"setpoint must be (p_CC_r, MR_PI_r, MR_CC_r, MR_GG_r), 4 values, got {sp.size}"
        )
    if not np.all(np.isfinite(sp)) or np.any(sp <= 0.0):
        raise KpiError(f"setpoint values must be positive and finite, got {sp.tolist()}")
    return sp


# --- all of them ---------------------------------------------------------------


def compute_kpis(
    t,
    x,
    u,
    scaling: Scaling,
    setpoint: Sequence[float] | np.ndarray,
    limits: OperationalLimits | None = None,
    window: KpiWindow | None = None,
    u_rate=None,
) -> Kpis:
    """The KPIs of one run.

    t (N,) [s since start command], strictly increasing; x (N, 12) and u (N, 5)
    non-dimensional states and sections at those times; setpoint in DESIGN.md
    order (p_CC_r non-dim, MR_PI_r, MR_CC_r, MR_GG_r); limits default to
    `nominal_limits()`; u_rate (N, 5) [1/s], when given, adds the sectional
    velocity limits. Raises KpiError on bad input.
    """
    t, x, u, u_rate = _as_trajectory(t, x, u, u_rate)
    sp = _as_setpoint(setpoint)
    win = KpiWindow() if window is None else window
    lim = nominal_limits() if limits is None else limits

    inside = t >= win.t_start_s
    if not inside.any():
        raise KpiError(
            f"the run ends at t = {t[-1]:.4g} s, before the analysed window starts "
            f"(t_start_s = {win.t_start_s:.4g} s)"
        )
    tw, xw, uw = t[inside], x[inside], u[inside]
    rw = None if u_rate is None else u_rate[inside]
    if len(tw) < 2:
        raise KpiError(f"the analysed window from {win.t_start_s:.4g} s holds a single sample")
    p_ref, mr_pi_ref, mr_cc_ref, mr_gg_ref = (float(v) for v in sp)
    p_cc = xw[:, _I_PCC]

    # final window: static errors and the final value
    final = tw >= tw[-1] - win.final_window_s
    mr_cc, mr_gg, mr_pi = (np.asarray(m, dtype=float) for m in scaling.mixture_ratios(xw))
    means: dict[str, float | None] = {}
    errors: dict[str, float | None] = {}
    for key, series, ref in (
        ("p_CC", p_cc, p_ref),
        ("MR_CC", mr_cc, mr_cc_ref),
        ("MR_GG", mr_gg, mr_gg_ref),
        ("MR_PI", mr_pi, mr_pi_ref),
    ):
        values = series[final]
        if np.all(np.isfinite(values)):
            mean = _time_mean(tw[final], values)
            means[key] = mean
            errors[key] = abs(mean - ref) / ref * 100.0
        else:  # a mixture ratio with a zero flow in the final window
            means[key], errors[key] = None, None

    band = win.settling_band_pct / 100.0
    p_final = means["p_CC"]  # p_CC is finite (checked), so its mean is set
    assert p_final is not None
    report = evaluate_limits(xw, uw, scaling, lim, u_rate=rw)
    violated = report.violation > 0.0
    # each sample stands for the interval up to the next one (left-point rule)
    dt = np.append(np.diff(tw), 0.0)
    # a margin below zero by rounding only (within evaluate_limits' tolerance) is held
    margin = np.where(violated, report.margin, np.maximum(report.margin, 0.0))
    verified = verification_time(tw, margin)

    return Kpis(
        settling_time_s=settling_time(tw, p_cc, p_ref, band * p_ref),
        overshoot_pct=max(0.0, float(np.max(p_cc - p_ref)) / p_ref * 100.0),
        constraints_verified_s=verified,
        static_error_pct=_frozen(errors),
        settling_time_final_value_s=settling_time(tw, p_cc, p_final, band * abs(p_final)),
        iae_p_cc_s=float(np.trapezoid(np.abs(p_cc - p_ref), tw)),
        max_omega=_frozen({"omega_H": float(np.max(xw[:, _I_WH])),
                           "omega_O": float(np.max(xw[:, _I_WO]))}),
        final_mean=_frozen(means),
        worst_violation=_frozen({n: float(v) for n, v in
                                 zip(report.names, np.max(report.violation, axis=0),
                                     strict=True)}),
        time_violated_s=_frozen({n: float(v) for n, v in
                                 zip(report.names, dt @ violated, strict=True)}),
        setpoint=_frozen({"p_CC_r": p_ref, "MR_PI_r": mr_pi_ref, "MR_CC_r": mr_cc_ref,
                          "MR_GG_r": mr_gg_ref}),
        window=win,
        t_first_s=float(tw[0]),
        t_end_s=float(tw[-1]),
        constraints_always_held=not violated.any(),
    )
