#!/usr/bin/env python3
"""KPIs and plots of one recorded run: scripts/report.py RUN.mcap [--out DIR].

Reads /lpre/state (x), /lpre/valve_sections_cmd or else /lpre/valve_angles
(u; angles are turned into sections) and /lpre/reference (its last message
gives p_CC_r = x_r[2] and the reference mixture ratios of the x_r flows; a
recording without it falls back to /lpre/setpoint), computes the KPIs of
lpre_plant.evaluation.kpis (the sectional velocity limits included unless --no-rates),
writes DIR/kpis.json and four PNG plots (p_cc, mixture_ratios,
speeds, sections) and prints the KPI table. Exit status 0, or 2 for a missing
file, a missing topic or unusable data.

The MCAP reading is a thin adapter (`load_run`) around `lpre_plant.recording.bag`
(--allow-truncated reads a recording whose writer was killed);
`arrays_from_series` and `report_from_arrays` do the work on plain arrays so
the tests need no recording. States are non-dimensional by the nominal
engine's equilibrium (`engine_scaling(build_engine())`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lpre_plant.errors import KpiError  # noqa: E402
from lpre_plant.evaluation.kpis import Kpis, KpiWindow, compute_kpis  # noqa: E402
from lpre_plant.graph.contract import (  # noqa: E402
    ANGLE_NAMES,
    REFERENCE_NAMES,
    SECTION_NAMES,
    SETPOINT_NAMES,
    STATE_NAMES,
    TOPIC_ANGLES,
    TOPIC_REFERENCE,
    TOPIC_SECTIONS_CMD,
    TOPIC_SETPOINT,
    TOPIC_STATE,
)
from lpre_plant.model.limits import OperationalLimits, nominal_limits  # noqa: E402
from lpre_plant.model.scaling import Scaling  # noqa: E402
from lpre_plant.model.valves import sections_from_angles  # noqa: E402

PLOT_NAMES = ("p_cc", "mixture_ratios", "speeds", "sections")
_I_PCC = 2


@dataclass(frozen=True)
class RunArrays:
    """What the KPIs need from a recording, on each topic's own time base [s].

    x (N, 12) and u (M, 5) non-dimensional; setpoint (p_CC_r, MR_PI_r,
    MR_CC_r, MR_GG_r); reference (17,) x_r and u_r when the recording has it
    (its last message); p_cc_r_history: (stamps, p_CC_r) of every reference
    message, for the plot of a run whose reference moves (throttling).
    """

    t_x_s: np.ndarray
    x: np.ndarray
    t_u_s: np.ndarray
    u: np.ndarray
    setpoint: np.ndarray
    reference: np.ndarray | None = None
    source: Mapping[str, Any] = field(default_factory=dict)
    p_cc_r_history: tuple[np.ndarray, np.ndarray] | None = None


@dataclass(frozen=True)
class Report:
    """The KPIs, the aligned arrays they came from and the files written."""

    kpis: Kpis
    t_s: np.ndarray
    x: np.ndarray
    u: np.ndarray
    files: tuple[pathlib.Path, ...]


# --- arrays ----------------------------------------------------------------------


def setpoint_from_reference(reference, scaling: Scaling) -> np.ndarray:
    """(p_CC_r, MR_PI_r, MR_CC_r, MR_GG_r) of a reference x_r (12) or x_r + u_r (17)."""
    x_r = np.asarray(reference, dtype=float)[:12]
    mr_cc, mr_gg, mr_pi = (float(m) for m in scaling.mixture_ratios(x_r))
    return np.array([x_r[_I_PCC], mr_pi, mr_cc, mr_gg])


def hold(t_src, values, t_dst) -> np.ndarray:
    """Zero-order hold: for each t_dst, the last row of values stamped at or before it.

    Every t_dst must be at or after t_src[0].
    """
    t_src = np.asarray(t_src, dtype=float)
    idx = np.searchsorted(t_src, np.asarray(t_dst, dtype=float), side="right") - 1
    if np.any(idx < 0):
        raise KpiError("hold: a destination time lies before the first source sample")
    return np.asarray(values, dtype=float)[idx]


def _rates(t_u: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Backward-difference sectional velocities of the commands [1/s], 0 for the first."""
    rate = np.zeros_like(u)
    rate[1:] = np.diff(u, axis=0) / np.diff(t_u)[:, None]
    return rate


def report_from_arrays(
    run: RunArrays,
    scaling: Scaling,
    *,
    limits: OperationalLimits | None = None,
    window: KpiWindow | None = None,
    check_rates: bool = True,
    out_dir: pathlib.Path | None = None,
) -> Report:
    """KPIs of a run whose state and sections come on different time bases.

    u is held (zero-order) onto the state times (of section samples sharing a
    time stamp the last counts); state samples before the first section
    sample are dropped. With check_rates (the default: the seed paper counts
    the valves' velocities among its hard constraints, Sec. 1) the sectional
    velocities of u, backward differences on u's own samples, are checked
    against their limits too. With out_dir, writes kpis.json and the plots.
    """
    t_u = np.asarray(run.t_u_s, dtype=float)
    u_src = np.asarray(run.u, dtype=float)
    t_x = np.asarray(run.t_x_s, dtype=float)
    x = np.asarray(run.x, dtype=float)
    if t_u.ndim != 1 or len(t_u) == 0 or u_src.shape != (len(t_u), 5):
        raise KpiError(f"sections must be (M, 5) with M times, got {u_src.shape} and "
                       f"{t_u.shape}")
    if t_x.ndim != 1 or x.shape != (len(t_x), 12):
        raise KpiError(f"states must be (N, 12) with N times, got {x.shape} and {t_x.shape}")
    if np.any(np.diff(t_u) < 0.0):
        raise KpiError("section times must not decrease")
    last = np.append(np.diff(t_u) > 0.0, True)  # the last of each run of equal stamps
    t_u, u_src = t_u[last], u_src[last]
    keep = t_x >= t_u[0]
    if keep.sum() < 2:
        raise KpiError(f"fewer than 2 state samples at or after the first section sample "
                       f"(t = {t_u[0]:.4g} s)")
    t, x = t_x[keep], x[keep]
    u = hold(t_u, u_src, t)
    u_rate = hold(t_u, _rates(t_u, u_src), t) if check_rates else None
    lim = nominal_limits() if limits is None else limits
    kpis = compute_kpis(t, x, u, scaling, run.setpoint, limits=lim, window=window,
                        u_rate=u_rate)
    files: tuple[pathlib.Path, ...] = ()
    if out_dir is not None:
        source = {**run.source, "check_rates": check_rates, "samples": len(t)}
        files = write_outputs(pathlib.Path(out_dir), kpis, t, x, u, scaling, lim, run, source)
    return Report(kpis=kpis, t_s=t, x=x, u=u, files=files)


# --- outputs ---------------------------------------------------------------------


def write_outputs(out: pathlib.Path, kpis: Kpis, t, x, u, scaling: Scaling,
                  limits: OperationalLimits, run: RunArrays,
                  source: Mapping[str, Any]) -> tuple[pathlib.Path, ...]:
    """DIR/kpis.json (KPIs + "source") and DIR/<PLOT_NAMES>.png; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    doc = {**kpis.as_dict(), "source": dict(source)}
    json_path = out / "kpis.json"
    json_path.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    figs = {
        "p_cc": _plot_p_cc(kpis, t, x, run.p_cc_r_history),
        "mixture_ratios": _plot_mixture_ratios(kpis, t, x, scaling, limits),
        "speeds": _plot_speeds(kpis, t, x, limits, run.reference),
        "sections": _plot_sections(kpis, t, u, limits, run.reference),
    }
    paths = [json_path]
    for name, fig in figs.items():
        path = out / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return tuple(paths)


def _mark_window(ax, kpis: Kpis) -> None:
    ax.axvline(kpis.t_first_s, color="0.6", lw=0.8, ls=":")
    ax.grid(True, lw=0.3)


def _finish_single(fig, ax, kpis: Kpis, ylabel: str):
    """Window marker, labels and legend of a one-axes time plot."""
    _mark_window(ax, kpis)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    return fig


def _finish_stack(fig, axes, kpis: Kpis, ylabels: Sequence[str]):
    """Window markers, labels and legends of stacked time plots sharing t."""
    for ax, ylabel in zip(axes, ylabels, strict=True):
        ax.set_ylabel(ylabel)
        _mark_window(ax, kpis)
        ax.legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def _plot_p_cc(kpis: Kpis, t, x, history=None):
    p_ref = kpis.setpoint["p_CC_r"]
    band = kpis.window.settling_band_pct / 100.0 * p_ref
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t, x[:, _I_PCC], label="p_CC")
    if history is not None and len(history[0]) > 1:  # a moving reference: draw it
        t_ref = np.append(np.maximum(history[0], t[0]), t[-1])
        p_hist = np.append(history[1], history[1][-1])
        ax.step(t_ref, p_hist, where="post", color="k", lw=0.8,
                label=f"p_CC_r ({len(history[0])} references; KPIs on the last)")
    else:
        ax.axhline(p_ref, color="k", lw=0.8, label="p_CC_r")
    ax.axhspan(p_ref - band, p_ref + band, color="g", alpha=0.15,
               label=f"+-{kpis.window.settling_band_pct:g} % band")
    if kpis.settling_time_s is not None:
        ax.axvline(kpis.settling_time_s, color="g", lw=0.8, ls="--",
                   label=f"settled {kpis.settling_time_s:.3f} s")
    return _finish_single(fig, ax, kpis, "p_CC [-]")


def _plot_mixture_ratios(kpis: Kpis, t, x, scaling: Scaling, limits: OperationalLimits):
    mrs = dict(zip(("MR_CC", "MR_GG", "MR_PI"), scaling.mixture_ratios(x), strict=True))
    bounds = {"MR_CC": limits.mr_cc, "MR_GG": limits.mr_gg, "MR_PI": limits.mr_pi}
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, (name, mr) in zip(axes, mrs.items(), strict=True):
        lo, hi = bounds[name]
        ax.plot(t, mr, label=name)
        ax.axhline(kpis.setpoint[f"{name}_r"], color="k", lw=0.8, label="reference")
        ax.axhline(lo, color="r", lw=0.8, ls="--", label="bounds")
        ax.axhline(hi, color="r", lw=0.8, ls="--")
        ax.set_ylim(0.5 * lo, 1.5 * hi)  # MRs are meaningless at the tiny early flows
    return _finish_stack(fig, axes, kpis, tuple(mrs))


def _plot_speeds(kpis: Kpis, t, x, limits: OperationalLimits, reference):
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, name in enumerate(("omega_H", "omega_O")):
        (line,) = ax.plot(t, x[:, i], label=name)
        ax.axhline(limits.omega_max[i], color=line.get_color(), lw=0.8, ls="--",
                   label=f"{name} max")
        if reference is not None:
            ax.axhline(reference[i], color=line.get_color(), lw=0.6, ls=":",
                       label=f"{name} reference")
    return _finish_single(fig, ax, kpis, "speed [-]")


def _plot_sections(kpis: Kpis, t, u, limits: OperationalLimits, reference):
    fig, axes = plt.subplots(5, 1, figsize=(8, 9), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, SECTION_NAMES, strict=True)):
        ax.plot(t, u[:, i], label=name)
        ax.axhline(limits.u_max[i], color="r", lw=0.8, ls="--", label="u_max")
        if reference is not None:
            ax.axhline(reference[12 + i], color="k", lw=0.6, ls=":", label="u_r")
    return _finish_stack(fig, axes, kpis, SECTION_NAMES)


def _fmt(value: float | None, spec: str, missing: str) -> str:
    return missing if value is None else format(value, spec)


def format_table(kpis: Kpis) -> str:
    """The KPI table (Markdown), in the order of the seed paper's Table 1."""
    rows = [
        ("Settling time (99 %)", "s", _fmt(kpis.settling_time_s, ".3f", "not settled")),
        ("Overshoot in p_CC", "%", f"{kpis.overshoot_pct:.2f}"),
        ("Constraints verification", "s",
         _fmt(kpis.constraints_verified_s, ".3f", "violated at end")
         + (" (held throughout)" if kpis.constraints_always_held else "")),
    ]
    rows += [(f"{key} static error", "%", _fmt(value, ".2f", "undefined"))
             for key, value in kpis.static_error_pct.items()]
    rows += [
        ("Settling time to final value (99 %)", "s",
         _fmt(kpis.settling_time_final_value_s, ".3f", "not settled")),
        ("IAE of p_CC", "s", f"{kpis.iae_p_cc_s:.4f}"),
        ("max omega_H", "-", f"{kpis.max_omega['omega_H']:.4f}"),
        ("max omega_O", "-", f"{kpis.max_omega['omega_O']:.4f}"),
    ]
    rows += [(f"worst violation {name} ({kpis.time_violated_s[name]:.3f} s violated)", "",
              f"{value:.4g}") for name, value in kpis.worst_violation.items() if value > 0.0]
    w0 = max(len(r[0]) for r in rows)
    w2 = max(len("value"), *(len(r[2]) for r in rows))
    lines = [f"| {'indicator':<{w0}} | unit | {'value':>{w2}} |",
             f"|{'-' * (w0 + 2)}|------|{'-' * (w2 + 2)}|"]
    lines += [f"| {name:<{w0}} | {unit:<4} | {value:>{w2}} |" for name, unit, value in rows]
    return "\n".join(lines)


# --- recording adapter -----------------------------------------------------------


def _columns(series, names: Sequence[str], topic: str) -> tuple[np.ndarray, np.ndarray]:
    """(t, data) of one series, checked against the topic's element names."""
    got = tuple(getattr(series, "names", ()) or ())
    data = np.asarray(series.data, dtype=float)
    if got and got[0] == "t" and got[1:] == tuple(names):
        data = data[:, 1:]
    elif got and got != tuple(names):
        raise KpiError(f"{topic}: expected elements {', '.join(names)}, got {', '.join(got)}")
    t = np.asarray(series.t, dtype=float)
    if data.ndim != 2 or data.shape != (len(t), len(names)) or len(t) == 0:
        raise KpiError(f"{topic}: expected ({len(t)}, {len(names)}) samples, got {data.shape}")
    return t, data


def arrays_from_series(series: Mapping[str, Any], scaling: Scaling,
                       u_source: str = "auto") -> RunArrays:
    """RunArrays from `lpre_plant.recording.bag.read_vectors` output (topic -> series).

    u_source: "cmd" (/lpre/valve_sections_cmd), "angles" (/lpre/valve_angles,
    converted to sections) or "auto" (cmd when recorded, else angles).
    """
    if TOPIC_STATE not in series:
        raise KpiError(f"the recording has no {TOPIC_STATE}")
    t_x, x = _columns(series[TOPIC_STATE], STATE_NAMES, TOPIC_STATE)
    if u_source == "auto":
        u_source = "cmd" if TOPIC_SECTIONS_CMD in series else "angles"
    if u_source == "cmd" and TOPIC_SECTIONS_CMD in series:
        u_topic = TOPIC_SECTIONS_CMD
        t_u, u = _columns(series[u_topic], SECTION_NAMES, u_topic)
    elif u_source == "angles" and TOPIC_ANGLES in series:
        u_topic = TOPIC_ANGLES
        t_u, alpha = _columns(series[u_topic], ANGLE_NAMES, u_topic)
        u = sections_from_angles(alpha)
    else:
        raise KpiError(f"the recording has no valve sections ({TOPIC_SECTIONS_CMD}) or "
                       f"angles ({TOPIC_ANGLES}) for u_source={u_source!r}")
    reference = None
    history = None
    if TOPIC_REFERENCE in series:
        t_ref, ref = _columns(series[TOPIC_REFERENCE], REFERENCE_NAMES, TOPIC_REFERENCE)
        reference = ref[-1]
        history = (np.asarray(t_ref), ref[:, _I_PCC].copy())
        setpoint, sp_topic = setpoint_from_reference(reference, scaling), TOPIC_REFERENCE
    elif TOPIC_SETPOINT in series:
        _, sp = _columns(series[TOPIC_SETPOINT], SETPOINT_NAMES, TOPIC_SETPOINT)
        setpoint, sp_topic = sp[-1], TOPIC_SETPOINT
    else:
        raise KpiError(f"the recording has neither {TOPIC_REFERENCE} nor {TOPIC_SETPOINT}")
    return RunArrays(t_x_s=t_x, x=x, t_u_s=t_u, u=u, setpoint=setpoint, reference=reference,
                     source={"u_topic": u_topic, "setpoint_topic": sp_topic},
                     p_cc_r_history=history)


def load_run(path: pathlib.Path, scaling: Scaling, u_source: str = "auto",
             allow_truncated: bool = False) -> RunArrays:
    """Read the topics the KPIs need from an MCAP recording (lpre_plant.recording.bag).

    All vector topics are read, because read_vectors refuses a requested topic
    that is absent and the u and setpoint topics have fallbacks.
    """
    from lpre_plant.recording.bag import read_vectors

    series = read_vectors(path, allow_truncated=allow_truncated)
    run = arrays_from_series(series, scaling, u_source)
    return dataclasses.replace(run, source={"recording": str(path), **run.source})


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", type=pathlib.Path, help="RUN.mcap")
    ap.add_argument("--out", type=pathlib.Path, default=None,
                    help="folder for kpis.json and the plots (default: the recording's)")
    ap.add_argument("--u-source", choices=("auto", "cmd", "angles"), default="auto",
                    help="valve sections from the commands or the actual angles")
    ap.add_argument("--t-start", type=float, default=KpiWindow().t_start_s,
                    help="start of the analysed window [s]")
    ap.add_argument("--final-window", type=float, default=KpiWindow().final_window_s,
                    help="length of the static-error window [s]")
    ap.add_argument("--no-rates", dest="check_rates", action="store_false",
                    help="leave the sectional velocity limits out of the constraint check")
    ap.add_argument("--allow-truncated", action="store_true",
                    help="read a recording whose writer was killed (no MCAP footer)")
    args = ap.parse_args(argv)
    if not args.recording.exists():
        print(f"report.py: no such recording: {args.recording}", file=sys.stderr)
        return 2
    out = args.recording.parent if args.out is None else args.out

    from lpre_plant.model.nlss import engine_scaling
    from lpre_plant.model.parameters import build_engine

    scaling = engine_scaling(build_engine())
    try:
        window = KpiWindow(t_start_s=args.t_start, final_window_s=args.final_window)
        run = load_run(args.recording, scaling, args.u_source, args.allow_truncated)
        report = report_from_arrays(run, scaling, window=window,
                                    check_rates=args.check_rates, out_dir=out)
    except ImportError as err:
        print(f"report.py: cannot read MCAP recordings here: {err}", file=sys.stderr)
        return 2
    except (ValueError, RuntimeError, OSError) as err:  # KpiError, RecordingError, ...
        print(f"report.py: {args.recording}: {err}", file=sys.stderr)
        return 2
    print(format_table(report.kpis))
    print(f"wrote {', '.join(str(p) for p in report.files)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
