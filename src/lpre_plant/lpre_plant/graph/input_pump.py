"""Serving a node's per-tick inputs cheaply: a bare wait set over the
subscriptions that carry ticks (`InputPump`) and the latest /clock read on
demand (`LatestClock`). rclpy only; light to import (the recorder uses it).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Collection, Iterator

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node

from lpre_plant.graph import contract as itf

__all__ = ["InputPump", "LatestClock", "take_all", "spin_until_quiet"]


def take_all(sub) -> Iterator[object]:
    """The messages queued on subscription `sub`, taken one by one without an executor."""
    with sub.handle:
        while (got := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
            yield got[0]


def spin_until_quiet(spin_once: Callable[[], object], count: Callable[[], int],
                     quiet_s: float, max_s: float) -> None:
    """Keep calling `spin_once` until `count()` (messages handled so far) has not
    changed for `quiet_s`, or `max_s` has passed: how a node asked to stop takes
    what is still queued (a loaded machine may lag its publishers by a second)."""
    deadline = time.monotonic() + max_s
    last, quiet_since = count(), time.monotonic()
    while time.monotonic() < deadline and time.monotonic() - quiet_since < quiet_s:
        spin_once()
        if (now := count()) != last:
            last, quiet_since = now, time.monotonic()


class InputPump:
    """Serves a node's per-tick subscriptions from a wait set of their own.

    rclpy's executor rebuilds its wait set and walks every entity of the node
    in Python for each message: about 0.35 ms of CPU per message at 1 kHz on
    the 2-core reference machine, twice what a bare wait on the subscriptions
    followed by taking every queued message costs (scripts/bench_transport.py;
    the figures are in docs/benchmarks.md). At 1 kHz ticks, in six processes on
    two cores, that difference is the graph's real-time factor. So the
    subscriptions that carry ticks are waited on here, each wake takes all
    their queued messages at once, and the executor (timers, services,
    the other subscriptions) is served every `service_period_s`: 50 ms, since
    one serving costs about 0.4 ms of CPU however little is due (an idle node
    spends 19 ms of CPU a second at 20 ms, 7.5 at 50 ms) and nothing it serves
    (the clock watchdog, readiness polls, parameter services) is per tick. The
    handler of a pumped subscription is its own callback, so a message taken by the
    executor instead is handled the same way.

    The bare wait set is rclpy's own `_rclpy.WaitSet`, the way
    `rclpy.wait_for_message` uses it.
    """

    def __init__(self, node: Node, executor: SingleThreadedExecutor,
                 topics: Collection[str] | None = None, service_period_s: float = 0.05,
                 batch_s: float = 0.0) -> None:
        """Pump the node's subscriptions on `topics` (None: all of them), also
        those it creates later (they are picked up at the next spin).

        batch_s: after handling messages, wait this long before the next wait,
        so that one wake takes several ticks' messages. For a node whose
        latency does not matter (the recorder); 0 for the nodes in the loop.
        """
        self.node, self.executor = node, executor
        self.batch_s = batch_s
        self._last_drain = 0.0
        self.topics = None if topics is None else frozenset(topics)
        self.service_period_s = service_period_s
        self._subs: list[tuple[object, Callable[[object], None]]] = []
        self._seen = 0
        self._wait_set = None
        self._next_service = 0.0

    def _pick_up(self) -> None:
        subs = list(self.node.subscriptions)
        if len(subs) == self._seen:
            return
        self._seen = len(subs)
        self._subs = [(sub, sub.callback) for sub in subs
                      if self.topics is None or sub.topic_name in self.topics]
        self._wait_set = (_rclpy.WaitSet(len(self._subs), 0, 0, 0, 0, 0,
                                         self.node.context.handle) if self._subs else None)

    def drain(self, until: Callable[[], bool] | None = None) -> int:
        """Handle every message already queued on the pumped subscriptions, or, with
        `until`, stop as soon as it holds after a message (the rest stay queued for the
        next drain)."""
        n = 0
        for sub, handler in self._subs:
            for msg in take_all(sub):
                handler(msg)
                n += 1
                if until is not None and until():
                    return n
        return n

    def spin_once(self, timeout_s: float, until: Callable[[], bool] | None = None) -> int:
        """Serve the executor when due, then wait up to `timeout_s` for pumped
        messages and handle them (up to the one after which `until` holds: `drain`);
        return how many were handled.

        `until` is for a node that waits for one input while its publisher is still
        sending a burst (the plant, a control period's angles): it goes on as soon as
        its input is in instead of taking the burst as it comes, which held the plant
        about 1 ms a period (10 angle messages of about 0.1 ms each)."""
        if not self.node.context.ok():
            raise ExternalShutdownException()
        self._pick_up()
        now = time.monotonic()
        if now >= self._next_service or self._wait_set is None:
            self._next_service = now + self.service_period_s
            self.executor.spin_once(timeout_sec=0 if self._wait_set is not None
                                    else min(timeout_s, self.service_period_s))
        if self._wait_set is None:
            return 0
        if self.batch_s > 0.0:
            rest = self._last_drain + self.batch_s - time.monotonic()
            if rest > 0.0:
                time.sleep(min(rest, timeout_s))
            self._last_drain = time.monotonic()
        n = self.drain(until)
        if n:
            return n
        wait_s = max(0.0, min(timeout_s, self._next_service - time.monotonic()))
        ws = self._wait_set
        ws.clear_entities()
        for sub, _ in self._subs:
            ws.add_subscription(sub.handle)
        try:
            ws.wait(int(wait_s * 1e9))
        except Exception:  # the context was shut down while waiting (SIGINT)
            if not self.node.context.ok():
                raise ExternalShutdownException() from None
            raise
        return self.drain(until)


class LatestClock:
    """The latest simulation time on /clock, read when asked, never per tick.

    A node on `use_sim_time` gets a /clock callback per publish (every control instant in
    lockstep, every plant tick in realtime);
    a node that only needs the time now and then (the preprocessor stamping
    a reference) reads it here instead: the subscription sits on a helper
    node outside every executor, keeps the last sample, and `now_s()` takes it.

    /clock (rosgraph_msgs/Clock) cannot carry a code, so it is trusted by its order: a
    /clock older than the newest one taken is dropped and counted (cause "clock went
    back", in the node's final line with its other drops); time never goes back here.
    """

    topic = itf.TOPIC_CLOCK

    def __init__(self, node: Node) -> None:
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        self._node = rclpy.create_node(f"{node.get_name()}_clock", context=node.context,
                                       start_parameter_services=False,
                                       enable_rosout=False)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.BEST_EFFORT)
        self._sub = self._node.create_subscription(Clock, itf.TOPIC_CLOCK, lambda _m: None, qos)
        self._t: float | None = None
        self.dropped = 0
        node.__dict__.setdefault("_lpre_inputs", []).append(self)  # node_support.drop_counts

    def now_s(self) -> float | None:
        """Simulation time [s] of the newest /clock received, None before the first."""
        for msg in take_all(self._sub):
            stamp = msg.clock  # type: ignore[attr-defined]  # a rosgraph_msgs/Clock
            t = stamp.sec + 1e-9 * stamp.nanosec
            if self._t is not None and t < self._t:
                self.dropped += 1
                continue
            self._t = t
        return self._t

    def counts(self) -> dict[str, int]:
        """Drops by cause (only "clock went back")."""
        return {"clock went back": self.dropped} if self.dropped else {}

    def destroy(self) -> None:
        self._node.destroy_node()
