"""One validation for every subscriber of the graph: owner, code, stamp, range.

`Admission.admit(msg)` takes a received Float64MultiArray and returns either the
unpacked ``(t, vector)`` or the cause it is dropped for (`Cause`):

* the contract's checks (`contract.unpack`): size, labels, layout; non-finite values;
* with the run's key (authentication): a valid code from the topic's owner
  (`contract.TOPIC_OWNERS`); unsigned, foreign-named and non-checking codes are dropped;
* the stamp: inside the run's span, and in lockstep exactly the one expected next
  (`TickSequence`: one message per tick or control instant; the duplicate, the past, the
  far future and an off-grid stamp are dropped) or not going back (`NonDecreasing`);
* the value's physical range (`range_check_for`): states and reference states positive
  and below `STATE_MAX`, sections within [0, u_max] widened by `SECTION_SLACK`, angles
  within the valve's travel [0, alpha_max].

No rclpy here (the readers can use it too); node_support.VectorInput logs and counts.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from lpre_plant.errors import MessageError
from lpre_plant.graph import authentication as auth
from lpre_plant.graph import contract as itf
from lpre_plant.graph.wire import decode_vector
from lpre_plant.model.valves import VALVE_SPECS, section_max

__all__ = ["Cause", "TickSequence", "NonDecreasing", "StampRule", "Admission", "range_check_for",
           "STATE_MAX", "SECTION_SLACK", "STAMP_TOLERANCE"]

#: Largest non-dimensional state taken (the nominal equilibrium is 1).
STATE_MAX = 1e3
#: Sections up to this fraction of u_max outside [0, u_max] are taken (the conversion
#: saturates them, as before); further out they are dropped.
SECTION_SLACK = 0.05
#: A stamp this fraction of a step away from the grid is off-grid.
STAMP_TOLERANCE = 1e-6


class Cause(enum.Enum):
    """Why a message was dropped (the words of the logs and the counts)."""

    MALFORMED = "malformed"  # size, labels or layout (contract.unpack)
    NON_FINITE = "non-finite"
    UNSIGNED = "unsigned"  # keyed node, message without a code
    FOREIGN = "foreign"  # a code in the name of a node that does not own the topic
    BAD_CODE = "bad code"  # a code that does not check (another key, altered message)
    OUT_OF_SPAN = "out of span"  # stamp outside the run's time span
    OFF_GRID = "off grid"  # stamp between two ticks / control instants
    DUPLICATE = "duplicate"  # the stamp of the last message taken
    PAST = "past"  # older than the last message taken
    FUTURE = "future"  # later than the stamp expected next
    OUT_OF_RANGE = "out of range"  # a value outside its physical range
    CLOCK_BACK = "clock went back"  # a /clock older than the newest one


@dataclass
class TickSequence:
    """Lockstep stamps: t0, t0 + step, t0 + 2 step, ... each exactly once, in order.

    `lockstep` False (realtime sampling): any stamp on or off the grid inside the span.
    """

    t0: float
    step_s: float
    t_end: float
    lockstep: bool = True
    next_index: int = 0

    def check(self, t: float, _v: np.ndarray) -> tuple[Cause, str] | None:
        if not self.t0 - self.step_s * STAMP_TOLERANCE <= t <= (
                self.t_end + self.step_s * (1 + STAMP_TOLERANCE)):
            return Cause.OUT_OF_SPAN, f"stamp {t!r} s outside {self.t0} .. {self.t_end} s"
        if not self.lockstep:
            return None
        index = round((t - self.t0) / self.step_s)
        if abs(t - (self.t0 + index * self.step_s)) > STAMP_TOLERANCE * self.step_s:
            return Cause.OFF_GRID, f"stamp {t:.6f} s is not on the {self.step_s} s grid"
        want = self.t0 + self.next_index * self.step_s
        if index == self.next_index - 1:
            return Cause.DUPLICATE, f"stamp {t:.6f} s again (expected {want:.6f} s)"
        if index < self.next_index:
            return Cause.PAST, f"stamp {t:.6f} s is past (expected {want:.6f} s)"
        if index > self.next_index:
            return Cause.FUTURE, f"stamp {t:.6f} s is ahead (expected {want:.6f} s)"
        self.next_index += 1
        return None


@dataclass
class NonDecreasing:
    """Event stamps (reference, setpoint): never older than the last taken, the same
    stamp only with other values, and at most `horizon_s` after `now()` (the node's
    newest simulation time; None before it has one: then `t_min` .. `t_max` only)."""

    now: Callable[[], float | None]
    horizon_s: float = 1.0
    t_min: float = 0.0
    t_max: float = math.inf
    last: tuple[float, bytes] | None = field(default=None)

    def check(self, t: float, v: np.ndarray) -> tuple[Cause, str] | None:
        if not self.t_min <= t <= self.t_max:
            return Cause.OUT_OF_SPAN, f"stamp {t!r} s outside {self.t_min} .. {self.t_max} s"
        now = self.now()
        if now is not None and t > now + self.horizon_s:
            return Cause.FUTURE, (f"stamp {t:.6f} s is more than {self.horizon_s} s after "
                                  f"the node's time {now:.6f} s")
        if self.last is not None:
            if t < self.last[0]:
                return Cause.PAST, f"stamp {t:.6f} s is before the last ({self.last[0]:.6f} s)"
            if t == self.last[0] and v.tobytes() == self.last[1]:
                return Cause.DUPLICATE, f"the message of {t:.6f} s again"
        self.last = (t, v.tobytes())
        return None


StampRule = TickSequence | NonDecreasing
RangeCheck = Callable[[np.ndarray], str | None]


def _within(names: tuple[str, ...], v: np.ndarray, lo: np.ndarray | float,
            hi: np.ndarray | float, what: str) -> str | None:
    bad = np.flatnonzero((v < lo) | (v > hi))
    if bad.size == 0:
        return None
    lo_a, hi_a = np.broadcast_to(lo, v.shape), np.broadcast_to(hi, v.shape)
    return "; ".join(f"{names[i]} = {v[i]:.6g} outside {what} {lo_a[i]:.6g} .. {hi_a[i]:.6g}"
                     for i in bad[:3])


# Lower bounds of a measured state during a start-up (non-dimensional): pressures are
# absolute, so > 0; the turbopumps start at rest and may be turned back a little by a
# backflow, never by a nominal speed (-1); a line's flow reverses in the start's
# transients (the nominal start reaches -0.19 of nominal through VGO), bounded like the
# forward flow.
_STATE_LO = np.array([-1.0 if n.startswith("omega") else
                      np.nextafter(0.0, 1.0) if n.startswith("p_") else -STATE_MAX
                      for n in itf.STATE_NAMES])


_STATE_LO_T = tuple(_STATE_LO.tolist())
_STATE_HI_T = (STATE_MAX,) * len(_STATE_LO_T)


def _inside(v: np.ndarray, lo: tuple[float, ...], hi: tuple[float, ...]) -> bool:
    """Every v[i] within [lo[i], hi[i]]: a few Python comparisons, where numpy's calls
    on a vector this short cost more than the comparing (a message per tick)."""
    return all(a <= x <= b for a, x, b in zip(lo, v.tolist(), hi, strict=True))


def _states(v: np.ndarray) -> str | None:
    if v.shape == (len(_STATE_LO_T),) and _inside(v, _STATE_LO_T, _STATE_HI_T):
        return None
    return _within(itf.STATE_NAMES, v, _STATE_LO, STATE_MAX, "states")


def _equilibrium_states(v: np.ndarray) -> str | None:
    """An equilibrium (a reference) runs: every state positive."""
    values = v.tolist()
    if not values or (min(values) > 0.0 and max(values) <= STATE_MAX):
        return None
    return _within(itf.STATE_NAMES, v, np.nextafter(0.0, 1.0), STATE_MAX, "states")


_U_MAX = section_max()
_U_LO, _U_HI = -SECTION_SLACK * _U_MAX, (1.0 + SECTION_SLACK) * _U_MAX
_ALPHA_MAX = np.array([s.alpha_max_rad for s in VALVE_SPECS])
_ALPHA_HI = _ALPHA_MAX * (1.0 + 1e-12)
_U_LO_T, _U_HI_T = tuple(_U_LO.tolist()), tuple(_U_HI.tolist())
_ALPHA_LO_T, _ALPHA_HI_T = (0.0,) * len(_ALPHA_HI), tuple(_ALPHA_HI.tolist())


def _sections(v: np.ndarray) -> str | None:
    if v.shape == (len(_U_LO_T),) and _inside(v, _U_LO_T, _U_HI_T):
        return None
    return _within(itf.SECTION_NAMES, v, _U_LO, _U_HI, "sections")


def _angles(v: np.ndarray) -> str | None:
    if v.shape == (len(_ALPHA_HI_T),) and _inside(v, _ALPHA_LO_T, _ALPHA_HI_T):
        return None
    return _within(itf.ANGLE_NAMES, v, 0.0, _ALPHA_HI, "the valve travel")


def _period_angles(v: np.ndarray) -> str | None:
    """A control period's angles (/lpre/valve_angles_period): each tick's within the
    valve travel, as on /lpre/valve_angles."""
    n = len(_ALPHA_HI_T)
    if v.size % n:
        return f"{v.size} angles are not whole ticks of {n} valves"
    ticks = v.size // n
    if _inside(v, _ALPHA_LO_T * ticks, _ALPHA_HI_T * ticks):
        return None
    rows = v.reshape(ticks, n)
    return "; ".join(f"tick {i}: {why}" for i, row in enumerate(rows)
                     if (why := _angles(row)) is not None)


def _reference(v: np.ndarray) -> str | None:
    n = len(itf.STATE_NAMES)
    return _equilibrium_states(v[:n]) or _sections(v[n:])


def _levels(v: np.ndarray) -> str | None:
    """The sequence's discrete commands: 0 (not given) or 1 (given)."""
    return _within(itf.SEQUENCE_EVENT_NAMES, v, 0.0, 1.0, "command levels")


def _setpoint(v: np.ndarray) -> str | None:
    return _within(itf.SETPOINT_NAMES, v, np.nextafter(0.0, 1.0), 1e3, "setpoint values")


_RANGES: Mapping[str, RangeCheck] = {
    itf.TOPIC_STATE: _states,
    itf.TOPIC_STATE_TRUE: _states,
    itf.TOPIC_STATE_SAMPLED: _states,
    itf.TOPIC_REFERENCE: _reference,
    itf.TOPIC_SECTIONS_CMD: _sections,
    itf.TOPIC_ANGLES_CMD: _angles,
    itf.TOPIC_ANGLES: _angles,
    itf.TOPIC_ANGLES_PERIOD: _period_angles,
    itf.TOPIC_SETPOINT: _setpoint,
    itf.TOPIC_SEQUENCE_EVENTS: _levels,
}


def range_check_for(topic: str) -> RangeCheck | None:
    """The physical-range check of a topic's vector (None: finite is all it needs)."""
    return _RANGES.get(topic)


class Admission:
    """Owner, code, stamp and range checks of one subscription (see the module text).

    key: the run's key (None: a node started alone; unsigned messages are taken and
    codes not checked). rule: the stamps expected (None: any finite stamp). names: the
    vector's element names when the run's differ from the contract's default (a period's
    angles in a run with another tick: contract.period_angle_names). The counts of
    each cause are in `dropped`; `taken` counts what passed.
    """

    def __init__(self, topic: str, key: bytes | None, rule: StampRule | None = None,
                 check_range: bool = True, names: tuple[str, ...] | None = None) -> None:
        self.topic = topic
        self.names = itf.VECTOR_TOPICS[topic].names if names is None else names
        self.owners = itf.owners_of(topic)
        self.key = key
        self.rule = rule
        self.range_check = range_check_for(topic) if check_range else None
        self.dropped: dict[Cause, int] = {}
        self.taken = 0

    def admit(self, msg: object) -> tuple[float, np.ndarray] | tuple[Cause, str]:
        """``(t, vector)`` for a message to take, else ``(cause, detail)`` (counted).

        `msg` is a Float64MultiArray or its serialized bytes (a raw subscription's; bytes
        that hold no Float64MultiArray are malformed)."""
        verdict = self._verdict(msg)
        if isinstance(verdict[0], Cause):
            cause = verdict[0]
            self.dropped[cause] = self.dropped.get(cause, 0) + 1
        else:
            self.taken += 1
        return verdict

    def _verdict(self, msg: object) -> tuple[float, np.ndarray] | tuple[Cause, str]:
        try:
            if isinstance(msg, (bytes, bytearray, memoryview)):
                msg = decode_vector(msg)
            t, v = itf.unpack(msg, self.names, topic=self.topic)
        except MessageError as err:
            text = str(err)
            cause = Cause.NON_FINITE if text.startswith("non-finite") else Cause.MALFORMED
            return cause, text
        if self.key is not None:
            why = auth.verify(msg, self.topic, self.owners, self.key)
            if why is not None:
                cause = {"unsigned": Cause.UNSIGNED, "foreign": Cause.FOREIGN}.get(
                    why, Cause.BAD_CODE)
                return cause, f"{why}: not a message of {' or '.join(self.owners)}"
        if self.range_check is not None and (why := self.range_check(v)) is not None:
            return Cause.OUT_OF_RANGE, why
        if self.rule is not None and (bad := self.rule.check(t, v)) is not None:
            return bad
        return t, v

    def counts(self) -> dict[str, int]:
        """The drops so far by cause word."""
        return {cause.value: n for cause, n in self.dropped.items()}
