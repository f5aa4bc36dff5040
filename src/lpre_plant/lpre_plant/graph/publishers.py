"""Foreign publishers on the contract's topics (DESIGN.md "Topics": one owner per topic).

For the launcher, before and during a run: `foreign_publishers(node)` asks the ROS graph
(`Node.get_publishers_info_by_topic`) who publishes each topic of the contract and returns
those whose node name is not the topic's owner (contract.TOPIC_OWNERS). `PublisherWatch`
is the launcher's own small node for that: a private rclpy context on the run's domain,
no executor (the graph cache is filled by the middleware's discovery threads), no signal
handlers (the launcher keeps its own), so a query costs well under a millisecond.

Importing this module imports rclpy and not the contract: the launcher makes its watch
before anything else, since the plant may start only once the watch is
DISCOVERY_SETTLE_S old, and the contract would put 0.05 s of CPU before it on this
machine (numpy, which the contract imports too, comes with the watch's node anyway:
rclpy's message modules import it). The contract is imported where it is used:
`foreign_publishers` and `input_topics`.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import time
from collections.abc import Collection, Iterator, Mapping
from dataclasses import dataclass
from types import TracebackType

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

__all__ = ["DISCOVERY_SETTLE_S", "ForeignPublisher", "PublisherWatch", "UNKNOWN_NODE_NAME",
           "foreign_publishers", "input_topics"]

#: How long a new participant may take to see a publisher that was on the domain before
#: it [s]. A participant that joins announces itself and the ones already there answer;
#: when that answer is lost (seen on this 2-core machine while many processes start), it
#: learns of them only at their next periodic announcement, every 3 s by Fast DDS's
#: default (leaseDuration_announcementperiod, which a foreign participant keeps).
#: scripts/bench_discovery.py (docs/benchmarks.md), 56 probes started 7 at a time after
#: the publisher: the graph listed it within 2.0 s of the probe's creation on the quiet
#: machine and 2.9 s while the test suite ran; 4 s is one period and a margin.
DISCOVERY_SETTLE_S = 4.0


@functools.cache
def input_topics() -> tuple[str, ...]:
    """The topics some node of the graph subscribes to (the others, /lpre/outputs and
    /lpre/controller_status, only the recorder hears): a foreign publisher on one of
    these can reach a node."""
    from lpre_plant.graph import contract as itf  # here: see the module docstring

    return (itf.TOPIC_CLOCK, itf.TOPIC_SETPOINT, itf.TOPIC_REFERENCE, itf.TOPIC_STATE,
            itf.TOPIC_STATE_SAMPLED, itf.TOPIC_SECTIONS_CMD, itf.TOPIC_ANGLES_CMD,
            itf.TOPIC_ANGLES, itf.TOPIC_ANGLES_PERIOD, itf.TOPIC_SEQUENCE_EVENTS)


@dataclass(frozen=True)
class ForeignPublisher:
    """A publisher of a contract topic that is not the topic's owner."""

    topic: str
    node_name: str
    node_namespace: str

    def describe(self) -> str:
        ns = self.node_namespace.rstrip("/")
        return f"{ns}/{self.node_name} publishes {self.topic}"


#: What the rmw reports as the node name of an endpoint discovered before its participant's
#: node information (rmw_dds_common's placeholder).
UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"


def foreign_publishers(node: Node, topics: Collection[str] | None = None,
                       also_allowed: Collection[str] = ()) -> list[ForeignPublisher]:
    """The publishers of `topics` (default: every contract topic) named neither as the
    topic's owner nor in `also_allowed` (e.g. the player when it replays), sorted."""
    from lpre_plant.graph import contract as itf  # here: see the module docstring

    found = []
    for topic in itf.TOPIC_OWNERS if topics is None else topics:
        owners = set(itf.owners_of(topic)) | set(also_allowed)
        for info in node.get_publishers_info_by_topic(topic):
            if info.node_name == UNKNOWN_NODE_NAME:
                continue  # discovered before its node's name: judged at the next look
            if info.node_name not in owners:
                found.append(ForeignPublisher(topic, info.node_name, info.node_namespace))
    return sorted(found, key=lambda f: (f.topic, f.node_name, f.node_namespace))


@contextlib.contextmanager
def _environment(values: Mapping[str, str | None]) -> Iterator[None]:
    """os.environ with `values` (None: unset) while the block runs."""
    old = {k: os.environ.get(k) for k in values}
    try:
        for k, v in values.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class PublisherWatch:
    """A node of the launcher's own on the run's domain that names foreign publishers.

    ``env``: the variables the middleware reads when the context starts (discovery range,
    RMW implementation), the same as the graph's nodes get; os.environ is restored after.
    Use as a context manager; `foreign()` asks the graph as it is now.
    """

    NODE_NAME = "lpre_sil_watch"

    def __init__(self, domain: int, env: Mapping[str, str | None] | None = None) -> None:
        self.domain, self.env = domain, dict(env or {})
        self.context: rclpy.context.Context | None = None
        self.node: Node | None = None
        self.created_s = math.inf

    def age_s(self) -> float:
        """Seconds since its participant was created (0 before)."""
        return max(0.0, time.monotonic() - self.created_s)

    def __enter__(self) -> PublisherWatch:
        with _environment(self.env):
            self.context = rclpy.context.Context()
            rclpy.init(context=self.context, domain_id=self.domain,
                       signal_handler_options=SignalHandlerOptions.NO)
            self.node = rclpy.create_node(self.NODE_NAME, context=self.context,
                                          start_parameter_services=False, enable_rosout=False)
        self.created_s = time.monotonic()
        return self

    def foreign(self, topics: Collection[str] | None = None,
                also_allowed: Collection[str] = ()) -> list[ForeignPublisher]:
        """`foreign_publishers` of this node's view of the graph."""
        assert self.node is not None, "PublisherWatch used outside its with block"
        return foreign_publishers(self.node, topics, also_allowed)

    def __exit__(self, kind: type[BaseException] | None, err: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.node is not None:
            self.node.destroy_node()
            self.node = None
        if self.context is not None:
            with contextlib.suppress(Exception):  # already shut down: nothing to undo
                rclpy.shutdown(context=self.context)
            self.context = None
