"""The live view of a run: the graph's topics served over the Foxglove WebSocket protocol.

`LiveView` starts a Foxglove SDK WebSocket server (on its own `foxglove.Context`, so
several can live in one process) and advertises one channel per topic of the graph
with the topic's ROS 2 schema (``ros2msg``, the same text the recorder writes:
`lpre_plant.recording.schemas.message_definition`), so the Foxglove app decodes the
CDR bytes it is sent as it decodes a recording. `forward` passes a message's serialized
CDR bytes on unchanged (no decode, no re-encode), logged at the simulation time it
holds (`lpre_plant.recording.cdr.message_stamp`). With ``named`` each vector topic also
gets a JSON channel ``TOPIC/named`` whose fields are the contract's element names, so a
Foxglove path reads ``/lpre/state/named.p_CC`` instead of ``/lpre/state.data[3]``; those
messages are the contract's `unpack` of the bytes (a message it refuses is counted, not
sent). The server's time (Foxglove's ``time`` capability) follows the newest /clock.

Nothing is decoded or sent for a channel no client subscribes to (`wanted` names the
topics somebody watches; the ROS node subscribes only to those), so a live view
nobody watches costs the run nothing but its advertisements.

The server binds 127.0.0.1 by default and refuses any host that is not a loopback
address unless ``allow_remote`` (`check_bind_host`): the bench's traffic is not
authenticated. This module imports no rclpy.
"""

from __future__ import annotations

import ipaddress
import json
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import foxglove

from lpre_plant.errors import MessageError, ParameterError, RecordingError
from lpre_plant.graph import contract as itf
from lpre_plant.recording.cdr import decode_vector_message, message_stamp
from lpre_plant.recording.layout import CLOCK_TYPE, SCHEMA_ENCODING, VECTOR_TYPE, msgtype_for
from lpre_plant.recording.schemas import message_definition

__all__ = [
    "DEFAULT_HOST",
    "DEFAULT_PORT",
    "DEFAULT_TOPICS",
    "NAMED_SUFFIX",
    "LiveView",
    "LiveViewSettings",
    "check_bind_host",
    "named_message",
    "named_schema",
    "named_topic",
]

#: Loopback only, unless told otherwise (`check_bind_host`).
DEFAULT_HOST = "127.0.0.1"
#: The Foxglove app's default port for a "Foxglove WebSocket" connection.
DEFAULT_PORT = 8765
#: /clock and the vector topics of the contract, those the recorder records.
DEFAULT_TOPICS: tuple[str, ...] = itf.recorded_topics()
#: The JSON channel of a vector topic with named fields is ``TOPIC + NAMED_SUFFIX``.
NAMED_SUFFIX = "/named"
#: Wall time between two broadcasts of the server time [s]: the app's playhead needs no
#: more than a frame's worth (50 Hz); one broadcast per /clock (1 kHz in realtime) would be waste.
_TIME_PERIOD_S = 0.02
#: The SDK's per-client queue of outgoing messages (its default is 1024): a lockstep burst
#: of 1 kHz states to a slow client drops the oldest, never slows the run.
_BACKLOG = 4096


def check_bind_host(host: str, allow_remote: bool) -> str:
    """The address to bind: ``host`` if it is a loopback address (or ``localhost``), or
    any IP address when ``allow_remote``; ParameterError naming the value otherwise."""
    if not isinstance(host, str) or not host.strip():
        raise ParameterError(f"parameter host must be an IP address, got {host!r}")
    if host == "localhost":
        return DEFAULT_HOST
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        raise ParameterError(f"parameter host must be an IP address (e.g. {DEFAULT_HOST}), "
                             f"got {host!r}") from None
    if not address.is_loopback and not allow_remote:
        raise ParameterError(
            f"parameter host {host!r} is not a loopback address: the live view serves the "
            f"run unauthenticated, so it binds only 127.0.0.1 or ::1 unless allow_remote:=true")
    return host


@dataclass(frozen=True)
class LiveViewSettings:
    """The live view's parameters, checked (each error names its parameter)."""

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    allow_remote: bool = False
    topics: tuple[str, ...] = DEFAULT_TOPICS
    named: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "host", check_bind_host(self.host, self.allow_remote))
        if isinstance(self.port, bool) or not isinstance(self.port, int) \
                or not 0 <= self.port <= 65535:
            raise ParameterError(f"parameter port must be an integer in 0..65535 (0: any free "
                                 f"port), got {self.port!r}")
        if not self.topics:
            raise ParameterError("parameter topics must name at least one topic")
        if len(set(self.topics)) != len(self.topics):
            raise ParameterError(f"parameter topics names a topic twice: {list(self.topics)}")
        for topic in self.topics:
            try:
                msgtype_for(topic)
            except RecordingError as err:
                raise ParameterError(f"parameter topics: {err}") from None


def named_topic(topic: str) -> str:
    """The JSON channel with named fields of a vector topic."""
    return topic + NAMED_SUFFIX


def named_schema(topic: str) -> dict[str, Any]:
    """The JSON schema of ``named_topic(topic)``: ``t`` and the contract's element names,
    all numbers, in the contract's order."""
    names = itf.VECTOR_TOPICS[topic].names
    return {
        "title": named_topic(topic).lstrip("/"),
        "description": f"{topic} ({itf.VECTOR_TOPICS[topic].kind}) with named fields; "
                       f"t is the simulation time [s]",
        "type": "object",
        "properties": {name: {"type": "number"} for name in ("t", *names)},
        "required": ["t", *names],
    }


def named_message(topic: str, raw: bytes | memoryview) -> dict[str, float]:
    """``{"t": t, name: value, ...}`` of a serialized vector message on ``topic``;
    MessageError for bytes that do not decode or that the contract's `unpack` refuses."""
    names = itf.VECTOR_TOPICS[topic].names
    t, values = itf.unpack(decode_vector_message(raw), names, topic=topic)
    return {"t": t, **dict(zip(names, values.tolist(), strict=True))}


class _Topic:
    """One topic's channels: the raw CDR one and, for a vector with ``named``, the JSON one."""

    def __init__(self, topic: str, named: bool, context: foxglove.Context) -> None:
        self.topic = topic
        self.msgtype = msgtype_for(topic)
        schema = foxglove.Schema(name=self.msgtype, encoding=SCHEMA_ENCODING,
                                 data=message_definition(self.msgtype).encode("utf-8"))
        self.raw = foxglove.Channel(topic, message_encoding="cdr", schema=schema,
                                    context=context)
        self.named = (foxglove.Channel(named_topic(topic), schema=named_schema(topic),
                                       context=context)
                      if named and self.msgtype == VECTOR_TYPE else None)

    def watched(self) -> bool:
        return self.raw.has_sinks() or (self.named is not None and self.named.has_sinks())

    def close(self) -> None:
        self.raw.close()
        if self.named is not None:
            self.named.close()


class LiveView:
    """The WebSocket server and its channels; `forward` what the graph publishes."""

    def __init__(self, settings: LiveViewSettings, *, name: str = "lpre live view") -> None:
        self.settings = settings
        self._context = foxglove.Context()
        self._topics = {topic: _Topic(topic, settings.named, self._context)
                        for topic in settings.topics}
        try:
            self._server = foxglove.start_server(
                name=name, host=settings.host, port=settings.port, context=self._context,
                capabilities=[foxglove.Capability.Time], supported_encodings=["cdr", "json"],
                message_backlog_size=_BACKLOG)
        except RuntimeError as err:  # the SDK's error for a port in use or a bad address
            for entry in self._topics.values():
                entry.close()
            raise ParameterError(f"parameter port: cannot serve on {settings.host}:"
                                 f"{settings.port}: {err}") from err
        #: Messages sent on a raw channel / a named channel, per topic (topics with some).
        self.forwarded: dict[str, int] = {}
        self.named_sent: dict[str, int] = {}
        #: Messages not sent on the named channel (the contract's unpack refused them).
        self.refused: dict[str, int] = {}
        self.clock_ns: int | None = None
        self._last_log_ns = 0
        self._next_time_s = 0.0
        self._closed = False

    @property
    def port(self) -> int:
        """The port the server listens on (the one chosen when the settings say 0)."""
        return int(self._server.port)

    @property
    def url(self) -> str:
        host = self.settings.host
        return f"ws://{f'[{host}]' if ':' in host else host}:{self.port}"

    def advertised(self) -> Mapping[str, str]:
        """Every channel's topic and schema name, raw and named."""
        out = {}
        for entry in self._topics.values():
            out[entry.topic] = entry.msgtype
            if entry.named is not None:
                out[entry.named.topic()] = str(entry.named.schema_name())
        return out

    def wanted(self) -> frozenset[str]:
        """The topics of the graph a client subscribes to now (raw or named)."""
        return frozenset(topic for topic, entry in self._topics.items() if entry.watched())

    def forward(self, topic: str, raw: bytes | memoryview) -> None:
        """Send one serialized message of ``topic`` to the clients that subscribe to it.

        Logged at the simulation time it holds; a message without a usable stamp at the
        newest /clock, else at the last log time (as the recorder logs it). A /clock
        message also moves the server's time (at most every 20 ms of wall time).
        """
        entry = self._topics.get(topic)
        if entry is None or self._closed:
            return
        log_ns, _ = message_stamp(entry.msgtype, raw)
        if log_ns is None:
            log_ns = self.clock_ns if self.clock_ns is not None else self._last_log_ns
        elif entry.msgtype == CLOCK_TYPE:
            self.clock_ns = log_ns if self.clock_ns is None else max(self.clock_ns, log_ns)
            self._broadcast_time()
        self._last_log_ns = log_ns
        if entry.raw.has_sinks():
            entry.raw.log(bytes(raw), log_time=log_ns)
            self.forwarded[topic] = self.forwarded.get(topic, 0) + 1
        if entry.named is not None and entry.named.has_sinks():
            try:
                doc = named_message(topic, raw)
            except MessageError:
                self.refused[topic] = self.refused.get(topic, 0) + 1
                return
            entry.named.log(json.dumps(doc, allow_nan=False).encode("utf-8"), log_time=log_ns)
            self.named_sent[topic] = self.named_sent.get(topic, 0) + 1

    def forward_many(self, messages: Iterable[tuple[str, bytes]]) -> None:
        for topic, raw in messages:
            self.forward(topic, raw)

    def _broadcast_time(self) -> None:
        now = time.monotonic()
        if now >= self._next_time_s and self.clock_ns is not None:
            self._next_time_s = now + _TIME_PERIOD_S
            self._server.broadcast_time(self.clock_ns)

    def close(self) -> None:
        """Stop the server and close the channels; idempotent."""
        if self._closed:
            return
        self._closed = True
        if self.clock_ns is not None:
            self._server.broadcast_time(self.clock_ns)
        self._server.stop()
        for entry in self._topics.values():
            entry.close()
