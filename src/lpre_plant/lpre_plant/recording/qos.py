"""Publishers' QoS profiles as rosbag2 records them in a channel's ``offered_qos_profiles``.

`OfferedQos` is one profile in rosbag2's words (``keep_last``, ``reliable``,
...), durations in ns; `parse_offered_qos` reads the YAML list of a channel's
metadata (version 9 words or the older integers). This module imports no rclpy.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import yaml

from lpre_plant.errors import RecordingError
from lpre_plant.graph import contract as itf
from lpre_plant.recording.layout import INFINITE_NS, NS_PER_S

__all__ = ["OfferedQos", "parse_offered_qos"]

_QOS_WORDS = MappingProxyType(
    {
        "history": ("system_default", "keep_last", "keep_all", "unknown"),
        "reliability": ("system_default", "reliable", "best_effort", "unknown", "best_available"),
        "durability": (
            "system_default", "transient_local", "volatile", "unknown", "best_available",
        ),
        "liveliness": (
            "system_default", "automatic", "manual_by_node", "manual_by_topic", "unknown",
            "best_available",
        ),
    }
)  # fmt: skip
_QOS_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


@dataclass(frozen=True)
class OfferedQos:
    """One publisher's QoS profile, in rosbag2's words (``keep_last``, ``reliable``...).

    Durations are in ns; `INFINITE_NS` is rmw's "infinite". A profile that a
    publisher reports through the graph has history ``unknown`` and depth 0,
    as in bags recorded by rosbag2.
    """

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = "automatic"
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self) -> None:
        for key, words in _QOS_WORDS.items():
            if getattr(self, key) not in words:
                raise RecordingError(
                    f"QoS {key} must be one of {', '.join(words)}; got {getattr(self, key)!r}"
                )
        if self.depth < 0:
            raise RecordingError(f"QoS depth must be >= 0, got {self.depth}")
        for key in _QOS_DURATIONS:
            if not 0 <= getattr(self, f"{key}_ns") <= INFINITE_NS:
                raise RecordingError(f"QoS {key} must be 0..{INFINITE_NS} ns")

    @classmethod
    def from_spec(cls, spec: itf.QosSpec) -> OfferedQos:
        """The profile a publisher built from the contract's `QosSpec` offers."""
        return cls(
            depth=spec.depth,
            durability="transient_local" if spec.transient_local else "volatile",
        )

    def to_dict(self) -> dict[str, Any]:
        """The mapping rosbag2 writes for this profile (durations as sec/nsec)."""
        out: dict[str, Any] = {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
        }
        for key in _QOS_DURATIONS:
            sec, nsec = divmod(getattr(self, f"{key}_ns"), NS_PER_S)
            out[key] = {"sec": sec, "nsec": nsec}
            if key == "lifespan":
                out["liveliness"] = self.liveliness
        out["avoid_ros_namespace_conventions"] = self.avoid_ros_namespace_conventions
        return out

    @classmethod
    def from_dict(cls, item: Mapping[str, Any]) -> OfferedQos:
        """Read one profile of rosbag2's YAML (version 9 words or older integers)."""
        try:
            kwargs: dict[str, Any] = {}
            for key, words in _QOS_WORDS.items():
                value = item[key]
                kwargs[key] = words[value] if isinstance(value, int) else str(value).lower()
            for key in _QOS_DURATIONS:
                value = item[key]
                kwargs[f"{key}_ns"] = min(
                    INFINITE_NS, int(value["sec"]) * NS_PER_S + int(value["nsec"])
                )
            kwargs["depth"] = int(item["depth"])
            kwargs["avoid_ros_namespace_conventions"] = bool(
                item["avoid_ros_namespace_conventions"]
            )
        except (KeyError, IndexError, TypeError, ValueError) as err:
            raise RecordingError(f"malformed QoS profile {dict(item)!r}: {err!r}") from err
        return cls(**kwargs)


def parse_offered_qos(text: str) -> tuple[OfferedQos, ...]:
    """The profiles of an ``offered_qos_profiles`` channel metadata value."""
    if not text.strip():
        return ()
    try:
        items = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise RecordingError(f"offered_qos_profiles is not YAML: {err}") from err
    if not isinstance(items, list):
        raise RecordingError(f"offered_qos_profiles must be a YAML list, got {items!r}")
    return tuple(OfferedQos.from_dict(item) for item in items)
