"""Foreign publishers on the contract's topics (DESIGN.md "Topics": one owner per topic).

For the launcher, before and during a run: `foreign_publishers(node)` asks the ROS graph
(`Node.get_publishers_info_by_topic`) who publishes each topic of the contract and returns
those whose node name is not the topic's owner (contract.TOPIC_OWNERS).
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

from rclpy.node import Node

from lpre_plant.graph import contract as itf

__all__ = ["ForeignPublisher", "foreign_publishers"]


@dataclass(frozen=True)
class ForeignPublisher:
    """A publisher of a contract topic that is not the topic's owner."""

    topic: str
    node_name: str
    node_namespace: str

    def describe(self) -> str:
        ns = self.node_namespace.rstrip("/")
        return f"{ns}/{self.node_name} publishes {self.topic}"


def foreign_publishers(node: Node, topics: Collection[str] | None = None,
                       also_allowed: Collection[str] = ()) -> list[ForeignPublisher]:
    """The publishers of `topics` (default: every contract topic) named neither as the
    topic's owner nor in `also_allowed` (e.g. the player when it replays), sorted."""
    found = []
    for topic in itf.TOPIC_OWNERS if topics is None else topics:
        owners = set(itf.owners_of(topic)) | set(also_allowed)
        for info in node.get_publishers_info_by_topic(topic):
            if info.node_name not in owners:
                found.append(ForeignPublisher(topic, info.node_name, info.node_namespace))
    return sorted(found, key=lambda f: (f.topic, f.node_name, f.node_namespace))
