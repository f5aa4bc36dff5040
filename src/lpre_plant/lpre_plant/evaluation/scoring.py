"""The one scoring path: a run's states and commands, on their own time bases, to its KPIs.

A run gives the state x (N, 12) at its sample times and the commanded valve
sections u (M, 5) at the control ticks, whether it comes from a recording of
the ROS graph (`lpre_plant.evaluation.recorded_run`) or from an in-process
closed loop (`lpre_controller.bench.campaign.run_one`). Both are scored here,
the same way and against the same limits (`scoring_limits()`):

* the commands are held (zero-order) onto the state times; of command samples
  sharing a time stamp the last counts, and state samples before the first
  command are dropped (`align_commands`);
* their sectional velocities are backward differences on the commands' own
  samples, 0 for the first (`command_rates`), held likewise and checked
  against the velocity limits unless check_rates is False;
* `score_run` hands the aligned arrays to `lpre_plant.evaluation.kpis.compute_kpis`;
* `score_plateaus` scores a run whose reference moves (throttling) per plateau of
  constant reference (`lpre_plant.evaluation.plateaus`), on the same aligned arrays
  and limits; `plateaus_of` does it on a run `score_run` has aligned already.

The limits are the nominal ones with the sectional-velocity bounds widened by
RATE_TOLERANCE (1e-9 relative): a command that moves by exactly its largest
step (u_prev +- rate dt, as every controller clips it) differentiates back to
rate (1 + ~1e-14), and that round-off must not count as a violation. The
tolerance `evaluate_limits` grants every bound (1e-9 of the bound) covers it
as well; the widening is kept because the campaign, the comparison and the
throttle study have always scored with it, and leaving it out would move the
throttle study's reported rate margins by 1e-9 of each limit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from lpre_plant.errors import KpiError
from lpre_plant.evaluation.kpis import Kpis, KpiWindow, compute_kpis
from lpre_plant.evaluation.plateaus import (
    MIN_PLATEAU_S,
    PlateauKpis,
    ReferenceHistory,
    ReferenceSegment,
    plateau_kpis,
    reference_segments,
)
from lpre_plant.model.limits import OperationalLimits, nominal_limits
from lpre_plant.model.scaling import N_U, N_X, Scaling

__all__ = [
    "RATE_TOLERANCE",
    "AlignedRun",
    "PlateauScores",
    "ScoredRun",
    "align_commands",
    "command_rates",
    "hold",
    "plateaus_of",
    "score_plateaus",
    "score_run",
    "scoring_limits",
]

#: Relative margin on the sectional-velocity limits when scoring (see scoring_limits).
RATE_TOLERANCE = 1e-9


@dataclass(frozen=True)
class AlignedRun:
    """States and the commands in force at the state times [s].

    t_s (N,), x (N, 12), u (N, 5); u_rate (N, 5) [1/s] the held command
    velocities, None when the rates are not checked.
    """

    t_s: np.ndarray
    x: np.ndarray
    u: np.ndarray
    u_rate: np.ndarray | None


@dataclass(frozen=True)
class ScoredRun:
    """The KPIs of a run, the limits they were checked against and the aligned arrays."""

    kpis: Kpis
    limits: OperationalLimits
    aligned: AlignedRun


@dataclass(frozen=True)
class PlateauScores:
    """The segments of constant reference of a run's analysed window and the KPIs of
    those long enough to be plateaus (`lpre_plant.evaluation.plateaus`)."""

    segments: tuple[ReferenceSegment, ...]
    plateaus: tuple[PlateauKpis, ...]
    min_length_s: float

    @property
    def moving(self) -> bool:
        """True when the run has more than one reference segment (a moving reference)."""
        return len(self.segments) > 1


def scoring_limits() -> OperationalLimits:
    """The limits every run is scored against: `nominal_limits()` with the
    sectional-velocity bounds widened by RATE_TOLERANCE (relative)."""
    lim = nominal_limits()
    return replace(lim, u_rate_max=lim.u_rate_max * (1.0 + RATE_TOLERANCE))


def hold(t_src, values, t_dst) -> np.ndarray:
    """Zero-order hold: for each t_dst, the last row of values stamped at or before it.

    t_src must not decrease; every t_dst must be at or after t_src[0].
    """
    t_src = np.asarray(t_src, dtype=float)
    idx = np.searchsorted(t_src, np.asarray(t_dst, dtype=float), side="right") - 1
    if np.any(idx < 0):
        raise KpiError("hold: a destination time lies before the first source sample")
    return np.asarray(values, dtype=float)[idx]


def command_rates(t_u, u) -> np.ndarray:
    """Backward-difference sectional velocities of commands u (M, 5) at t_u (M,) [1/s].

    The first sample's velocity is 0; t_u must strictly increase.
    """
    t_u = np.asarray(t_u, dtype=float)
    u = np.asarray(u, dtype=float)
    rate = np.zeros_like(u)
    rate[1:] = np.diff(u, axis=0) / np.diff(t_u)[:, None]
    return rate


def align_commands(t_x_s, x, t_u_s, u, *, check_rates: bool = True) -> AlignedRun:
    """Hold commands u (stamped t_u_s) onto the state times t_x_s; see the module docstring.

    Raises KpiError for shapes that do not match their times, command times
    that decrease, or fewer than 2 state samples at or after the first command.
    """
    t_u = np.asarray(t_u_s, dtype=float)
    u_src = np.asarray(u, dtype=float)
    t_x = np.asarray(t_x_s, dtype=float)
    x = np.asarray(x, dtype=float)
    if t_u.ndim != 1 or len(t_u) == 0 or u_src.shape != (len(t_u), N_U):
        raise KpiError(f"sections must be (M, {N_U}) with M times, got {u_src.shape} and "
                       f"{t_u.shape}")
    if t_x.ndim != 1 or x.shape != (len(t_x), N_X):
        raise KpiError(f"states must be (N, {N_X}) with N times, got {x.shape} and "
                       f"{t_x.shape}")
    if np.any(np.diff(t_u) < 0.0):
        raise KpiError("section times must not decrease")
    last = np.append(np.diff(t_u) > 0.0, True)  # the last of each run of equal stamps
    t_u, u_src = t_u[last], u_src[last]
    keep = t_x >= t_u[0]
    if keep.sum() < 2:
        raise KpiError(f"fewer than 2 state samples at or after the first section sample "
                       f"(t = {t_u[0]:.4g} s)")
    t, x = t_x[keep], x[keep]
    u_rate = hold(t_u, command_rates(t_u, u_src), t) if check_rates else None
    return AlignedRun(t_s=t, x=x, u=hold(t_u, u_src, t), u_rate=u_rate)


def score_run(
    t_x_s,
    x,
    t_u_s,
    u,
    setpoint: Sequence[float] | np.ndarray,
    scaling: Scaling,
    *,
    limits: OperationalLimits | None = None,
    window: KpiWindow | None = None,
    check_rates: bool = True,
) -> ScoredRun:
    """The KPIs of a run whose states (t_x_s, x) and commands (t_u_s, u) have their own times.

    setpoint in DESIGN.md order (p_CC_r, MR_PI_r, MR_CC_r, MR_GG_r); limits
    default to `scoring_limits()`, window to `KpiWindow()`. Raises KpiError on
    unusable input.
    """
    aligned = align_commands(t_x_s, x, t_u_s, u, check_rates=check_rates)
    lim = scoring_limits() if limits is None else limits
    kpis = compute_kpis(aligned.t_s, aligned.x, aligned.u, scaling, setpoint, limits=lim,
                        window=window, u_rate=aligned.u_rate)
    return ScoredRun(kpis=kpis, limits=lim, aligned=aligned)


def plateaus_of(aligned: AlignedRun, t_ref_s, setpoints, scaling: Scaling, *,
                limits: OperationalLimits | None = None, window: KpiWindow | None = None,
                min_length_s: float = MIN_PLATEAU_S) -> PlateauScores:
    """`score_plateaus` of a run aligned already (`ScoredRun.aligned`): the segments
    within the analysed window [max(window.t_start_s, first sample), last sample]."""
    win = KpiWindow() if window is None else window
    lim = scoring_limits() if limits is None else limits
    history = ReferenceHistory(np.asarray(t_ref_s, dtype=float),
                               np.asarray(setpoints, dtype=float))
    t = aligned.t_s
    segments = reference_segments(history, max(win.t_start_s, float(t[0])), float(t[-1]))
    plateaus = plateau_kpis(t, aligned.x, aligned.u, segments, scaling, limits=lim,
                            window=win, u_rate=aligned.u_rate, min_length_s=min_length_s)
    return PlateauScores(segments=segments, plateaus=plateaus, min_length_s=min_length_s)


def score_plateaus(
    t_x_s,
    x,
    t_u_s,
    u,
    t_ref_s,
    setpoints,
    scaling: Scaling,
    *,
    limits: OperationalLimits | None = None,
    window: KpiWindow | None = None,
    check_rates: bool = True,
    min_length_s: float = MIN_PLATEAU_S,
) -> PlateauScores:
    """The run of `score_run` scored per plateau of constant reference.

    t_ref_s (K,) and setpoints (K, 4), DESIGN.md order: the reference in force from
    t_ref_s[k] on (for an in-process run, e.g. the control ticks and the setpoint each
    tick tracked; consecutive equal setpoints are one segment). The commands are
    aligned and the limits default as in `score_run`, so a plateau's limits are the
    whole run's, restricted to its samples. Raises KpiError on unusable input.
    """
    aligned = align_commands(t_x_s, x, t_u_s, u, check_rates=check_rates)
    return plateaus_of(aligned, t_ref_s, setpoints, scaling, limits=limits, window=window,
                       min_length_s=min_length_s)
