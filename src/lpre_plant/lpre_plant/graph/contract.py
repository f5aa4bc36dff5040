"""The topic contract of the bench: vector names, topic names, QoS, pack/unpack.

Every vector topic carries a ``std_msgs/Float64MultiArray`` whose ``data[0]``
is the simulation time in seconds and whose remaining elements are the
vector, in the order of the name tuples below (the seed paper's order, see
DESIGN.md). ``layout.dim[0].label`` spells the element names,
``"t," + ",".join(names)``, and ``size`` = ``stride`` = ``len(data)``.

This module imports no rclpy at module level, so the libraries, scripts and
tests can use it without a ROS context; `QosSpec.to_rclpy` imports rclpy only
when a node asks for a profile.
"""

from __future__ import annotations

import array
import enum
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from lpre_plant.errors import MessageError
from lpre_plant.graph.authentication import parse_mac_label
from lpre_plant.model.scaling import SECTION_NAMES as _MODEL_SECTION_NAMES
from lpre_plant.model.scaling import STATE_NAMES as _MODEL_STATE_NAMES

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile

__all__ = [
    "ANGLE_NAMES",
    "DEFAULT_PERIOD_TICKS",
    "CLOCK_QOS",
    "CONTROLLER_STATUS_NAMES",
    "DATA_QOS",
    "LATCHED_QOS",
    "OWNER_ACTUATOR",
    "OWNER_CONTROLLER",
    "OWNER_CONVERSION",
    "OWNER_OPERATOR",
    "OWNER_PLANT",
    "OWNER_PREPROC",
    "OWNER_THROTTLE",
    "TOPIC_OWNERS",
    "OUTPUT_NAMES",
    "REFERENCE_NAMES",
    "SECTION_NAMES",
    "SEQUENCE_EVENT_NAMES",
    "SETPOINT_NAMES",
    "STATE_NAMES",
    "TOPIC_ANGLES",
    "TOPIC_ANGLES_CMD",
    "TOPIC_ANGLES_PERIOD",
    "TOPIC_CLOCK",
    "TOPIC_CONTROLLER_STATUS",
    "TOPIC_OUTPUTS",
    "TOPIC_REFERENCE",
    "TOPIC_SECTIONS_CMD",
    "TOPIC_SEQUENCE_EVENTS",
    "TOPIC_SETPOINT",
    "TOPIC_STATE",
    "TOPIC_STATE_SAMPLED",
    "TOPIC_STATE_TRUE",
    "VECTOR_TOPICS",
    "ControllerPhase",
    "ControllerStatusCode",
    "QosSpec",
    "VectorTopic",
    "label_for",
    "owners_of",
    "period_angle_names",
    "recorded_topics",
    "pack",
    "packed_data",
    "qos_for",
    "unpack",
]

# --- vectors -----------------------------------------------------------------

#: x, non-dimensional by the nominal equilibrium.
# The state and section orders are the model's (scaling.py, the seed paper's order).
STATE_NAMES: tuple[str, ...] = _MODEL_STATE_NAMES

SECTION_NAMES: tuple[str, ...] = _MODEL_SECTION_NAMES

#: alpha, valve angles in rad, same valve order as SECTION_NAMES.
ANGLE_NAMES: tuple[str, ...] = tuple("alpha_" + name[2:] for name in SECTION_NAMES)

#: Ticks in a control period of the default run: CONTROL_PERIOD_S / PLANT_TICK_S of
#: model.open_loop_run, 10 ms / 1 ms (a test checks that they agree). A run with another
#: tick names its own count (`period_angle_names`).
DEFAULT_PERIOD_TICKS = 10


def period_angle_names(ticks: int) -> tuple[str, ...]:
    """The element names of a control period's valve angles (/lpre/valve_angles_period):
    ANGLE_NAMES of the period's first tick with the suffix ``_0``, then those of the next
    tick with ``_1``, ..., up to ``_{ticks - 1}``."""
    if isinstance(ticks, bool) or not isinstance(ticks, int) or ticks < 1:
        raise MessageError(f"a control period has a whole number of ticks >= 1, got {ticks!r}")
    return tuple(f"{name}_{i}" for i in range(ticks) for name in ANGLE_NAMES)


#: Setpoint: chamber pressure (non-dim) and the three mixture ratios.
SETPOINT_NAMES: tuple[str, ...] = ("p_CC_r", "MR_PI_r", "MR_CC_r", "MR_GG_r")

#: Reference: the equilibrium state x_r followed by its valve sections u_r.
REFERENCE_NAMES: tuple[str, ...] = STATE_NAMES + SECTION_NAMES

#: Dimensional values for monitoring, published by the plant on /lpre/outputs.
#: thrust_kN is a vacuum-thrust estimate; T_GG_K the gas-generator (turbine
#: inlet) temperature; the flows are total propellant flows.
OUTPUT_NAMES: tuple[str, ...] = (
    "p_CC_bar",
    "p_GG_bar",
    "MR_CC",
    "MR_GG",
    "MR_PI",
    "omega_H_rpm",
    "omega_O_rpm",
    "thrust_kN",
    "mdot_total_kg_s",
    "mdot_LOX_kg_s",
    "mdot_LH2_kg_s",
    "T_GG_K",
)

#: The discrete commands of the start sequence, published by the controller node at
#: every control step: 1.0 once the command has been given (fire the solid-propellant
#: starter, the gas-generator igniter, the chamber igniter), else 0.0. The plant lights
#: each one when it sees its level go to 1 (plus its own hardware delay).
SEQUENCE_EVENT_NAMES: tuple[str, ...] = ("starter", "gg_igniter", "cc_igniter")

#: Controller diagnostics, one message per controller step. ``status`` holds a
#: ControllerStatusCode; ``deadline_miss`` is the running count of deadline misses
#: (real-time mode; 0.0 in lockstep); ``reference_t`` the stamp [s] of the
#: /lpre/reference the step used (the one in force: a refused reference is not), the
#: report's reference; ``phase`` a ControllerPhase, the start sequence (0) or the
#: closed loop (1) (trailing fields: DESIGN.md's first five stay first).
CONTROLLER_STATUS_NAMES: tuple[str, ...] = (
    "solve_time_ms",
    "status",
    "cost",
    "max_violation",
    "slack",
    "iterations",
    "deadline_miss",
    "reference_t",
    "phase",
)


class ControllerPhase(enum.IntEnum):
    """Values of the ``phase`` element of /lpre/controller_status."""

    SEQUENCE = 0  # the start sequencer commands the valves and the igniters
    CLOSED_LOOP = 1  # the closed-loop controller (or the open loop's held command)


class ControllerStatusCode(enum.IntEnum):
    """Values of the ``status`` element of /lpre/controller_status."""

    OK = 0  # solved (or a controller without a solver, e.g. PID)
    SUBOPTIMAL = 1  # stopped early (iteration or time limit); a usable command was sent
    INFEASIBLE = 2  # solver reported infeasibility; fallback command sent
    FAILED = 3  # solver error; fallback command sent


def label_for(names: Sequence[str]) -> str:
    """The ``layout.dim[0].label`` of a vector with these element names."""
    return "t," + ",".join(names)


# --- topics and QoS -----------------------------------------------------------

TOPIC_CLOCK = "/clock"
TOPIC_SETPOINT = "/lpre/setpoint"
TOPIC_REFERENCE = "/lpre/reference"
TOPIC_STATE = "/lpre/state"
TOPIC_OUTPUTS = "/lpre/outputs"
TOPIC_SECTIONS_CMD = "/lpre/valve_sections_cmd"
TOPIC_ANGLES_CMD = "/lpre/valve_angles_cmd"
TOPIC_ANGLES = "/lpre/valve_angles"
TOPIC_CONTROLLER_STATUS = "/lpre/controller_status"
TOPIC_SEQUENCE_EVENTS = "/lpre/sequence_events"
#: The plant's true state (non-dimensional, STATE_NAMES), what the KPIs score; /lpre/state
#: is what the sensors measure of it.
TOPIC_STATE_TRUE = "/lpre/state_true"
#: /lpre/state at the control instants only (the same messages' values), the controller's
#: input: in lockstep the plant publishes it as soon as a control instant's state is
#: integrated, before that period's other ticks go out on /clock and /lpre/state, so the
#: controller, conversion and actuator work while the plant publishes them.
TOPIC_STATE_SAMPLED = "/lpre/state_sampled"
#: /lpre/valve_angles of a whole control period in one message, the plant's input in
#: lockstep: stamped at the period's first tick, the angles of each of its ticks in tick
#: order (`period_angle_names`). The actuator sends it before the same values go out tick
#: by tick on /lpre/valve_angles, which is what the recording keeps: the plant then takes
#: one message a period instead of ten (docs/benchmarks.md). Not recorded (`recorded`).
TOPIC_ANGLES_PERIOD = "/lpre/valve_angles_period"


#: The node that publishes each topic (DESIGN.md "Topics"): the name its process gives
#: `Node.__init__`. A subscriber in a keyed graph takes a message only with a code made
#: in one of these names. /lpre/setpoint: the throttle node, or an operator's tool that
#: holds the run's key and signs as "lpre_operator".
OWNER_PLANT = "lpre_plant"
OWNER_PREPROC = "lpre_preproc"
OWNER_CONTROLLER = "lpre_controller"
OWNER_CONVERSION = "lpre_conversion"
OWNER_ACTUATOR = "lpre_actuator"
OWNER_THROTTLE = "lpre_throttle"
OWNER_OPERATOR = "lpre_operator"

TOPIC_OWNERS: Mapping[str, tuple[str, ...]] = MappingProxyType({
    TOPIC_CLOCK: (OWNER_PLANT,),
    TOPIC_STATE: (OWNER_PLANT,),
    TOPIC_OUTPUTS: (OWNER_PLANT,),
    TOPIC_STATE_TRUE: (OWNER_PLANT,),
    TOPIC_STATE_SAMPLED: (OWNER_PLANT,),
    TOPIC_SEQUENCE_EVENTS: (OWNER_CONTROLLER,),
    TOPIC_REFERENCE: (OWNER_PREPROC,),
    TOPIC_SECTIONS_CMD: (OWNER_CONTROLLER,),
    TOPIC_CONTROLLER_STATUS: (OWNER_CONTROLLER,),
    TOPIC_ANGLES_CMD: (OWNER_CONVERSION,),
    TOPIC_ANGLES: (OWNER_ACTUATOR,),
    TOPIC_ANGLES_PERIOD: (OWNER_ACTUATOR,),
    TOPIC_SETPOINT: (OWNER_THROTTLE, OWNER_OPERATOR),
})


def owners_of(topic: str) -> tuple[str, ...]:
    """The node names allowed to publish `topic` (KeyError for a topic not in the contract)."""
    try:
        return TOPIC_OWNERS[topic]
    except KeyError:
        raise KeyError(f"unknown topic {topic!r}; known topics: "
                       f"{', '.join(TOPIC_OWNERS)}") from None


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as plain data: reliable, keep-last ``depth``, optionally latched."""

    depth: int
    transient_local: bool = False

    def to_rclpy(self) -> QoSProfile:
        """Build the rclpy profile (imports rclpy)."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        durability = (
            DurabilityPolicy.TRANSIENT_LOCAL if self.transient_local else DurabilityPolicy.VOLATILE
        )
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.depth,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=durability,
        )


#: Streams: reliable and deep enough to hold a whole 0 to 3 s start-up of ticks
#: (3001 states), so a subscriber that stalls (a slow solve during a fast
#: replay) loses nothing.
DATA_QOS = QosSpec(depth=3100)
#: /lpre/reference: latched, so a controller that starts late still gets it.
LATCHED_QOS = QosSpec(depth=1, transient_local=True)
#: /clock publisher; rclpy's own /clock subscription is best effort, depth 1,
#: which a reliable publisher serves.
CLOCK_QOS = QosSpec(depth=10)


@dataclass(frozen=True)
class VectorTopic:
    """One Float64MultiArray topic: its element names (of the default run), a short kind
    word, its QoS, and whether the recorder and the live view take it (`recorded`: False
    for a topic that only carries, grouped for the loop, values another topic records)."""

    topic: str
    kind: str
    names: tuple[str, ...]
    qos: QosSpec
    recorded: bool = True

    @property
    def label(self) -> str:
        return label_for(self.names)


def _registry(entries: Iterable[VectorTopic]) -> Mapping[str, VectorTopic]:
    return MappingProxyType({entry.topic: entry for entry in entries})


#: Every vector topic of the graph, keyed by topic name.
VECTOR_TOPICS: Mapping[str, VectorTopic] = _registry(
    [
        VectorTopic(TOPIC_SETPOINT, "setpoint", SETPOINT_NAMES, DATA_QOS),
        VectorTopic(TOPIC_REFERENCE, "reference", REFERENCE_NAMES, LATCHED_QOS),
        VectorTopic(TOPIC_STATE, "state", STATE_NAMES, DATA_QOS),
        VectorTopic(TOPIC_STATE_TRUE, "true state", STATE_NAMES, DATA_QOS),
        VectorTopic(TOPIC_STATE_SAMPLED, "sampled state", STATE_NAMES, DATA_QOS),
        VectorTopic(TOPIC_SEQUENCE_EVENTS, "sequence events", SEQUENCE_EVENT_NAMES, DATA_QOS),
        VectorTopic(TOPIC_OUTPUTS, "outputs", OUTPUT_NAMES, DATA_QOS),
        VectorTopic(TOPIC_SECTIONS_CMD, "valve sections", SECTION_NAMES, DATA_QOS),
        VectorTopic(TOPIC_ANGLES_CMD, "valve angle commands", ANGLE_NAMES, DATA_QOS),
        VectorTopic(TOPIC_ANGLES, "valve angles", ANGLE_NAMES, DATA_QOS),
        VectorTopic(TOPIC_ANGLES_PERIOD, "valve angles of a control period",
                    period_angle_names(DEFAULT_PERIOD_TICKS), DATA_QOS, recorded=False),
        VectorTopic(
            TOPIC_CONTROLLER_STATUS, "controller status", CONTROLLER_STATUS_NAMES, DATA_QOS
        ),
    ]
)


def recorded_topics() -> tuple[str, ...]:
    """/clock and the vector topics a recording holds, in contract order."""
    return (TOPIC_CLOCK, *(t for t, entry in VECTOR_TOPICS.items() if entry.recorded))


# Kind words for error messages when no topic is given (angle names: either angle topic).
_KIND_BY_NAMES: Mapping[tuple[str, ...], str] = MappingProxyType(
    {entry.names: entry.kind for entry in VECTOR_TOPICS.values()} | {ANGLE_NAMES: "valve angles"}
)


def qos_for(topic: str) -> QosSpec:
    """The QoS of a topic of the graph (``/clock`` included)."""
    if topic == TOPIC_CLOCK:
        return CLOCK_QOS
    try:
        return VECTOR_TOPICS[topic].qos
    except KeyError:
        known = ", ".join([TOPIC_CLOCK, *VECTOR_TOPICS])
        raise KeyError(f"unknown topic {topic!r}; known topics: {known}") from None


# --- pack / unpack --------------------------------------------------------------


def _describe(names: tuple[str, ...], topic: str | None) -> str:
    if topic is not None and topic in VECTOR_TOPICS:
        kind = VECTOR_TOPICS[topic].kind
    else:
        kind = _KIND_BY_NAMES.get(names, "values")
    where = f" on {topic}" if topic else ""
    return f"{1 + len(names)} elements (t + {len(names)} {kind}){where}"


def _check_names(names: Sequence[str]) -> tuple[str, ...]:
    if isinstance(names, str):
        raise MessageError(f"names must be a sequence of element names, got the string {names!r}")
    names = tuple(names)
    if not names:
        raise MessageError("names must not be empty")
    for name in names:
        if not isinstance(name, str) or not name or "," in name or name != name.strip():
            raise MessageError(
                f"element names must be non-empty strings without commas or "
                f"surrounding spaces, got {name!r}"
            )
    return names


#: Name tuples already checked, with their label: the few vectors of the graph come with
#: every message, so each is checked and spelt once (bounded: a flood of distinct name
#: tuples only stops the caching).
_CHECKED_NAMES: dict[tuple[str, ...], str] = {}
_CHECKED_NAMES_MAX = 256


def _names_and_label(names: Sequence[str]) -> tuple[tuple[str, ...], str]:
    """`_check_names` and `label_for`, from the cache for a tuple checked before."""
    if type(names) is tuple:
        try:
            label = _CHECKED_NAMES.get(names)
        except TypeError:  # an unhashable element: _check_names says what is wrong
            label = None
        if label is not None:
            return names, label
    checked = _check_names(names)
    label = label_for(checked)
    if len(_CHECKED_NAMES) < _CHECKED_NAMES_MAX:
        _CHECKED_NAMES[checked] = label
    return checked, label


def _non_finite(values: np.ndarray, names: tuple[str, ...]) -> str:
    bad = np.flatnonzero(~np.isfinite(values))
    return ", ".join(f"{names[i]}={float(values[i])!r}" for i in bad)


def packed_data(
    t: float, values: Sequence[float] | np.ndarray, names: Sequence[str]
) -> tuple[str, array.array]:
    """``(label, data)`` of the message holding ``values`` (ordered as ``names``) at
    simulation time ``t`` [s]: ``data`` = ``[t, *values]`` as an ``array('d')``.

    Raises MessageError when the number of values does not match the names or
    when ``t`` or a value is not finite, so nothing malformed is ever sent.
    `pack` builds the message object from it, `wire.encode_vector` its bytes.
    """
    names, label = _names_and_label(names)
    try:
        vector = np.asarray(values, dtype=np.float64)
        t = float(t)
    except (TypeError, ValueError) as err:
        raise MessageError(f"cannot pack {_describe(names, None)}: {err}") from err
    if vector.shape != (len(names),):
        raise MessageError(
            f"expected a vector of {len(names)} values ({', '.join(names)}), "
            f"got shape {vector.shape}"
        )
    if not math.isfinite(t):
        raise MessageError(f"simulation time t must be finite, got {t!r}")
    data = array.array("d", [t])
    data.frombytes(vector.tobytes())
    # the sum of finite values is finite unless it overflows: only then, or with a NaN or
    # an infinity among them, is each value looked at
    if not math.isfinite(sum(data)):
        bad = _non_finite(vector, names)
        if bad:
            raise MessageError(f"refusing to pack non-finite values: {bad}")
    return label, data


def pack(
    t: float, values: Sequence[float] | np.ndarray, names: Sequence[str]
) -> Float64MultiArray:
    """Build the message holding ``values`` (ordered as ``names``) at simulation time ``t`` [s].

    Raises MessageError as `packed_data`, so nothing malformed is ever sent.
    """
    label, data = packed_data(t, values, names)
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=len(data), stride=len(data))]
    msg.layout.data_offset = 0
    msg.data = data
    return msg


def unpack(
    msg: Float64MultiArray, names: Sequence[str], *, topic: str | None = None
) -> tuple[float, np.ndarray]:
    """Check ``msg`` against ``names`` and return ``(t, vector)``.

    ``t`` is the simulation time [s]; ``vector`` a fresh float64 array in the
    order of ``names``. ``topic`` only makes the error messages say where the
    message came from. Raises MessageError for a message of another type, a
    missing or inconsistent layout, a wrong element count, wrong labels or a
    non-finite value. A second dim is accepted only as a code's ("mac:OWNER:HEX", size 0,
    stride 0: authentication.sign); whether the code checks is the subscriber's test
    (graph.admission), not unpack's.
    """
    names, label = _names_and_label(names)
    raw = getattr(msg, "data", None)
    layout = getattr(msg, "layout", None)
    # a well-formed message (every message of a run) is taken after the few comparisons
    # below; anything else goes through the checks that say what is wrong
    if (type(raw) is array.array and raw.typecode == "d" and len(raw) == 1 + len(names)
            and layout is not None and layout.data_offset == 0):
        dims = layout.dim
        n = len(raw)
        if (dims and dims[0].size == n and dims[0].stride == n and dims[0].label == label
                and _dims_ok(dims) and math.isfinite(sum(raw))):
            data = np.array(raw, dtype=np.float64)
            return float(data[0]), data[1:]
    return _unpack_checked(msg, names, topic)


def _unpack_checked(
    msg: Float64MultiArray, names: tuple[str, ...], topic: str | None
) -> tuple[float, np.ndarray]:
    """`unpack` of a message that is not plainly well formed: MessageError saying why,
    or ``(t, vector)`` for one that is after all (a sum of finite values that overflows)."""
    expected = _describe(names, topic)
    where = f" on {topic}" if topic else ""
    layout = getattr(msg, "layout", None)
    raw = getattr(msg, "data", None)
    if layout is None or raw is None:
        raise MessageError(
            f"expected a std_msgs/Float64MultiArray{where}, got {type(msg).__name__}"
        )
    if not layout.dim:
        raise MessageError(
            f"missing layout{where}: layout.dim is empty, expected one dimension "
            f"labelled {label_for(names)!r}"
        )
    try:
        data = np.array(raw, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise MessageError(f"data{where} is not a sequence of float64: {err}") from err
    if data.shape != (1 + len(names),):
        raise MessageError(f"expected {expected}, got {data.size}")
    dim = layout.dim[0]
    if not _dims_ok(layout.dim) or layout.data_offset != 0:
        raise MessageError(
            f"expected one layout dimension with data_offset 0{where}, got "
            f"{len(layout.dim)} dimensions and data_offset {layout.data_offset} (a second "
            f"is taken only as a code's: label 'mac:OWNER:HEX', size 0)"
        )
    if dim.size != data.size or dim.stride != data.size:
        raise MessageError(
            f"layout{where} says size {dim.size}, stride {dim.stride}; "
            f"expected both = {data.size} (len(data))"
        )
    if dim.label != label_for(names):
        raise MessageError(_label_mismatch(dim.label, names, where))
    bad = _non_finite(data, ("t", *names))
    if bad:
        raise MessageError(f"non-finite values{where}: {bad}")
    return float(data[0]), data[1:]


def _dims_ok(dims: Sequence[MultiArrayDimension]) -> bool:
    """One dim, or one and the code's (authentication.sign): label "mac:OWNER:HEX", size 0."""
    if len(dims) == 1:
        return True
    if len(dims) != 2:
        return False
    mac = dims[1]
    return mac.size == 0 and mac.stride == 0 and parse_mac_label(mac.label) is not None


def _label_mismatch(label: str, names: tuple[str, ...], where: str) -> str:
    got = label.split(",")
    want = ["t", *names]
    for index, (g, w) in enumerate(zip(got, want, strict=False)):
        if g != w:
            first = f"element {index} is {g!r}, expected {w!r}"
            break
    else:
        first = f"{len(got)} labels for {len(want)} elements"
    return f"wrong labels{where}: {first} (expected {label_for(names)!r}, got {label!r})"
