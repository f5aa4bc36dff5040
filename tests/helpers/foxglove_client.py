"""The client side of the Foxglove WebSocket protocol, as much as the tests need: a real
WebSocket connection (the `websockets` package) that reads the server's advertisements,
subscribes to channels and keeps the message frames it gets."""

from __future__ import annotations

import json
import struct
import time

from websockets.sync.client import ClientConnection, connect

#: The subprotocol the SDK's server speaks (the same messages as the older
#: foxglove.websocket.v1, which it no longer accepts; the Foxglove app offers both).
SUBPROTOCOL = "foxglove.sdk.v1"
_OP_MESSAGE_DATA = 0x01
_OP_TIME = 0x02


class FoxgloveClient:
    """The client side of the Foxglove WebSocket protocol, as much as the tests need."""

    def __init__(self, url: str) -> None:
        self.ws: ClientConnection = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=10)
        self.channels: dict[str, dict] = {}
        self.by_subscription: dict[int, str] = {}
        self.messages: list[tuple[str, int, bytes]] = []
        self.times: list[int] = []

    def close(self) -> None:
        self.ws.close()

    def _take(self, frame: str | bytes) -> None:
        if isinstance(frame, str):
            doc = json.loads(frame)
            if doc.get("op") == "advertise":
                for channel in doc["channels"]:
                    self.channels[channel["topic"]] = channel
            return
        if frame[0] == _OP_MESSAGE_DATA:
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            self.messages.append((self.by_subscription[sub_id], log_time, bytes(frame[13:])))
        elif frame[0] == _OP_TIME:
            self.times.append(struct.unpack_from("<Q", frame, 1)[0])

    def pump(self, until, timeout_s: float) -> None:
        """Read frames until `until()` or TimeoutError after timeout_s."""
        deadline = time.monotonic() + timeout_s
        while not until():
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"client: condition not met within {timeout_s} s; "
                                   f"{len(self.messages)} messages, channels "
                                   f"{sorted(self.channels)}")
            try:
                self._take(self.ws.recv(timeout=min(left, 0.2)))
            except TimeoutError:
                continue

    def pump_for(self, seconds: float) -> None:
        """Read every frame that comes for `seconds`."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                self._take(self.ws.recv(timeout=min(left, 0.2)))
            except TimeoutError:
                continue

    def subscribe(self, topics) -> None:
        subs = []
        for topic in topics:
            sub_id = len(self.by_subscription) + 1
            self.by_subscription[sub_id] = topic
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def received(self, topic: str) -> list[tuple[int, bytes]]:
        return [(log_time, data) for name, log_time, data in self.messages if name == topic]
