"""The arrays the KPIs need, taken from a recording of the ROS graph.

A recording holds /lpre/state (x), /lpre/valve_sections_cmd or else
/lpre/valve_angles (u; angles are turned into sections) and /lpre/reference:
the reference the controller used gives p_CC_r = x_r[2] and the reference
mixture ratios of the x_r flows (a recording without it falls back to
/lpre/setpoint). Which one the controller used is what its last
/lpre/controller_status says (``reference_t``, the stamp of the reference in
force: a reference the controller refused is never scored against); a recording
whose status has no such field is scored against the last reference, as before.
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
)
from lpre_plant.model.scaling import Scaling
from lpre_plant.model.valves import sections_from_angles

__all__ = [
    "U_SOURCES",
    "RunArrays",
    "arrays_from_series",
    "describe_skipped",
    "load_run",
    "reference_in_force",
    "setpoint_from_reference",
    "skipped_messages",
]

#: Where u comes from: the commands, the actual angles, or the commands when recorded.
U_SOURCES = ("auto", "cmd", "angles")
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
    hits = np.isclose(t_ref[:, None], used_t[None, :], rtol=0.0, atol=1e-9)
    last = np.flatnonzero(hits[:, -1])
    if last.size == 0:
        return None
    return int(last[-1]), hits.any(axis=1)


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
    used: tuple[int, np.ndarray] | None = None
    if TOPIC_REFERENCE in series:
        t_ref, ref = _columns(series[TOPIC_REFERENCE], REFERENCE_NAMES, TOPIC_REFERENCE)
        used = reference_in_force(series.get(TOPIC_CONTROLLER_STATUS), np.asarray(t_ref))
        if used is None:  # no reference_t in the status: the last reference, as before
            reference = ref[-1]
            history = (np.asarray(t_ref), ref[:, _I_PCC].copy())
        else:
            reference = ref[used[0]]
            history = (np.asarray(t_ref)[used[1]], ref[used[1], _I_PCC].copy())
        setpoint, sp_topic = setpoint_from_reference(reference, scaling), TOPIC_REFERENCE
    elif TOPIC_SETPOINT in series:
        _, sp = _columns(series[TOPIC_SETPOINT], SETPOINT_NAMES, TOPIC_SETPOINT)
        setpoint, sp_topic = sp[-1], TOPIC_SETPOINT
    else:
        raise KpiError(f"the recording has neither {TOPIC_REFERENCE} nor {TOPIC_SETPOINT}")
    source: dict[str, Any] = {"u_topic": u_topic, "setpoint_topic": sp_topic}
    if sp_topic == TOPIC_REFERENCE and used is not None:
        source["reference_t"] = float(t_ref[used[0]])  # the controller's, from its status
    return RunArrays(t_x_s=t_x, x=x, t_u_s=t_u, u=u, setpoint=setpoint, reference=reference,
                     source=source,
                     p_cc_r_history=history)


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
