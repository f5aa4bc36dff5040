"""The arrays the KPIs need, taken from a recording of the ROS graph.

A recording holds the state x, /lpre/valve_sections_cmd or else /lpre/valve_angles
(u; angles are turned into sections) and /lpre/reference. The state scored is the
plant's true state, /lpre/state_true, when the recording has it, else /lpre/state
(older recordings; without sensors the two are equal); ``source["state_topic"]`` says
which. The reference the controller used gives p_CC_r = x_r[2] and the reference
mixture ratios of the x_r flows (a recording without it falls back to
/lpre/setpoint). Which one the controller used is what its last
/lpre/controller_status says (``reference_t``, the stamp of the reference in
force: a reference the controller refused is never scored against); a recording
whose status has no such field is scored against the last reference, as before.
The references in force over the run (`RunArrays.reference_history`) are those the
controller's steps name, each from the first step that used it (without
``reference_t``: every reference from its stamp; without /lpre/reference: every
setpoint), for the per-plateau scoring (`lpre_plant.evaluation.plateaus`). The events
of the run (`events.events_from_series`) come with the arrays, so the report reads the
recording once.
`arrays_from_series` turns the reader's series (topic -> t, data, names) into
a `RunArrays` on plain arrays; `load_run` reads them from an MCAP file with
`lpre_plant.recording` (imported when first needed).
"""

from __future__ import annotations

import dataclasses
import pathlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lpre_plant.errors import KpiError
from lpre_plant.evaluation.events import Event, events_from_series
from lpre_plant.evaluation.plateaus import ReferenceHistory
from lpre_plant.graph.contract import (
    ANGLE_NAMES,
    REFERENCE_NAMES,
    SECTION_NAMES,
    SETPOINT_NAMES,
    STATE_NAMES,
    TOPIC_ANGLES,
    TOPIC_CONTROLLER_STATUS,
    TOPIC_REFERENCE,
    TOPIC_SECTIONS_CMD,
    TOPIC_SETPOINT,
    TOPIC_STATE,
    TOPIC_STATE_TRUE,
)
from lpre_plant.model.scaling import Scaling
from lpre_plant.model.valves import sections_from_angles

__all__ = [
    "STAMP_MATCH_S",
    "U_SOURCES",
    "RunArrays",
    "arrays_from_series",
    "describe_skipped",
    "load_run",
    "reference_in_force",
    "references_per_step",
    "setpoint_from_reference",
    "skipped_messages",
]

#: Where u comes from: the commands, the actual angles, or the commands when recorded.
U_SOURCES = ("auto", "cmd", "angles")
_I_PCC = 2
#: A status's reference_t names the reference stamped within this [s] (both are the same
#: float of simulation time; 1 ns, the recording's log-time resolution).
STAMP_MATCH_S = 1e-9


@dataclass(frozen=True)
class RunArrays:
    """What the KPIs need from a recording, on each topic's own time base [s].

    x (N, 12) and u (M, 5) non-dimensional; setpoint (p_CC_r, MR_PI_r,
    MR_CC_r, MR_GG_r); reference (17,) x_r and u_r when the recording has it
    (its last message); p_cc_r_history: (stamps, p_CC_r) of every reference
    message, for the plot of a run whose reference moves (throttling);
    reference_history: the setpoints in force over the run, from when each was first in
    force (module docstring); events: the ignitions and hand-overs the recording holds.
    """

    t_x_s: np.ndarray
    x: np.ndarray
    t_u_s: np.ndarray
    u: np.ndarray
    setpoint: np.ndarray
    reference: np.ndarray | None = None
    source: Mapping[str, Any] = field(default_factory=dict)
    p_cc_r_history: tuple[np.ndarray, np.ndarray] | None = None
    reference_history: ReferenceHistory | None = None
    events: tuple[Event, ...] = ()


def setpoint_from_reference(reference, scaling: Scaling) -> np.ndarray:
    """(p_CC_r, MR_PI_r, MR_CC_r, MR_GG_r) of a reference x_r (12) or x_r + u_r (17)."""
    x_r = np.asarray(reference, dtype=float)[:12]
    mr_cc, mr_gg, mr_pi = (float(m) for m in scaling.mixture_ratios(x_r))
    return np.array([x_r[_I_PCC], mr_pi, mr_cc, mr_gg])


def reference_in_force(status: Any, t_ref: np.ndarray) -> tuple[int, np.ndarray] | None:
    """(index of the reference the controller used last, mask of the references it used
    at any step) from /lpre/controller_status's ``reference_t``; None when the status has no
    such field or no step, or names a stamp that is not among the references `t_ref`."""
    names = tuple(getattr(status, "names", ()) or ())
    if status is None or "reference_t" not in names or len(status.t) == 0:
        return None
    used_t = np.asarray(status.data, dtype=float)[:, names.index("reference_t")]
    hits = np.isclose(t_ref[:, None], used_t[None, :], rtol=0.0, atol=STAMP_MATCH_S)
    last = np.flatnonzero(hits[:, -1])
    if last.size == 0:
        return None
    return int(last[-1]), hits.any(axis=1)


def references_per_step(status: Any, t_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(times, reference indices) of the controller's steps whose ``reference_t`` names a
    reference of `t_ref` (of equal stamps, the last recorded); steps naming none (before
    the first reference the status carries -1) are left out. Empty without the field."""
    names = tuple(getattr(status, "names", ()) or ())
    if status is None or "reference_t" not in names or len(status.t) == 0 or len(t_ref) == 0:
        return np.empty(0), np.empty(0, dtype=int)
    used_t = np.asarray(status.data, dtype=float)[:, names.index("reference_t")]
    order = np.argsort(t_ref, kind="stable")  # equal stamps stay in file order
    sorted_t = np.asarray(t_ref, dtype=float)[order]
    j = np.searchsorted(sorted_t, used_t + STAMP_MATCH_S, side="right") - 1
    jc = np.clip(j, 0, None)
    hit = (j >= 0) & (np.abs(sorted_t[jc] - used_t) <= STAMP_MATCH_S)
    return np.asarray(status.t, dtype=float)[hit], order[jc[hit]]


def _setpoints(references: np.ndarray, scaling: Scaling) -> np.ndarray:
    """(K, 4) setpoints of (K, 17) references (`setpoint_from_reference`, row by row)."""
    x_r = np.asarray(references, dtype=float)[:, :12]
    mr_cc, mr_gg, mr_pi = (np.asarray(m, dtype=float) for m in scaling.mixture_ratios(x_r))
    return np.column_stack([x_r[:, _I_PCC], mr_pi, mr_cc, mr_gg])


def _history_in_force(status: Any, t_ref: np.ndarray, ref: np.ndarray,
                      scaling: Scaling) -> ReferenceHistory:
    """The references the controller's steps used, each from the first step of a run of
    steps that used it; every reference from its stamp without ``reference_t``."""
    setpoints = _setpoints(ref, scaling)
    t_steps, idx = references_per_step(status, t_ref)
    if len(idx) == 0:
        return ReferenceHistory(np.asarray(t_ref, dtype=float), setpoints)
    first = np.append(True, idx[1:] != idx[:-1])
    return ReferenceHistory(t_steps[first], setpoints[idx[first]])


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
    """RunArrays from the recording reader's `read_vectors` output (topic -> series).

    u_source: "cmd" (/lpre/valve_sections_cmd), "angles" (/lpre/valve_angles,
    converted to sections) or "auto" (cmd when recorded, else angles).
    """
    state_topic = TOPIC_STATE_TRUE if TOPIC_STATE_TRUE in series else TOPIC_STATE
    if state_topic not in series:
        raise KpiError(f"the recording has no {TOPIC_STATE} (nor {TOPIC_STATE_TRUE})")
    t_x, x = _columns(series[state_topic], STATE_NAMES, state_topic)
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
    used: tuple[int, np.ndarray] | None = None
    if TOPIC_REFERENCE in series:
        t_ref, ref = _columns(series[TOPIC_REFERENCE], REFERENCE_NAMES, TOPIC_REFERENCE)
        status = series.get(TOPIC_CONTROLLER_STATUS)
        used = reference_in_force(status, np.asarray(t_ref))
        in_force = _history_in_force(status, np.asarray(t_ref), ref, scaling)
        if used is None:  # no reference_t in the status: the last reference, as before
            reference = ref[-1]
            history = (np.asarray(t_ref), ref[:, _I_PCC].copy())
        else:
            reference = ref[used[0]]
            history = (np.asarray(t_ref)[used[1]], ref[used[1], _I_PCC].copy())
        setpoint, sp_topic = setpoint_from_reference(reference, scaling), TOPIC_REFERENCE
    elif TOPIC_SETPOINT in series:
        t_sp, sp = _columns(series[TOPIC_SETPOINT], SETPOINT_NAMES, TOPIC_SETPOINT)
        setpoint, sp_topic = sp[-1], TOPIC_SETPOINT
        in_force = ReferenceHistory(np.asarray(t_sp, dtype=float), sp)
    else:
        raise KpiError(f"the recording has neither {TOPIC_REFERENCE} nor {TOPIC_SETPOINT}")
    source: dict[str, Any] = {"state_topic": state_topic, "u_topic": u_topic,
                              "setpoint_topic": sp_topic}
    if sp_topic == TOPIC_REFERENCE and used is not None:
        source["reference_t"] = float(t_ref[used[0]])  # the controller's, from its status
    return RunArrays(t_x_s=t_x, x=x, t_u_s=t_u, u=u, setpoint=setpoint, reference=reference,
                     source=source, p_cc_r_history=history, reference_history=in_force,
                     events=tuple(events_from_series(series)))


def load_run(path: pathlib.Path, scaling: Scaling, u_source: str = "auto",
             allow_truncated: bool = False) -> RunArrays:
    """Read the topics the KPIs need from an MCAP recording.

    All vector topics are read, because read_vectors refuses a requested topic
    that is absent and the u and setpoint topics have fallbacks.
    allow_truncated reads a recording whose writer was killed (no footer) or
    that is damaged (its readable records). Messages the nodes would drop are
    skipped by the reader; their counts go into source["skipped_messages"].
    """
    from lpre_plant.recording.reader import read_vectors

    series = read_vectors(path, allow_truncated=allow_truncated)
    skipped = skipped_messages(series)
    try:
        run = arrays_from_series(series, scaling, u_source)
    except KpiError as err:
        if not skipped:
            raise
        raise KpiError(f"{err} (skipped as the nodes would drop them: "
                       f"{describe_skipped(skipped)})") from err
    source = {"recording": str(path), **run.source}
    if skipped:  # only then: a clean run's kpis.json is unchanged
        source["skipped_messages"] = skipped
    return dataclasses.replace(run, source=source)


def skipped_messages(series: Mapping[str, Any]) -> dict[str, dict[str, int]]:
    """``{topic: {cause: count}}`` of the messages the reader skipped (empty topics left out)."""
    return {topic: dict(s.skipped) for topic, s in series.items() if getattr(s, "skipped", None)}


def describe_skipped(skipped: Mapping[str, Mapping[str, int]]) -> str:
    """``/lpre/state: 2 refused, 1 stamp out of span; ...``."""
    return "; ".join(f"{topic}: " + ", ".join(f"{n} {cause}" for cause, n in causes.items())
                     for topic, causes in skipped.items())
