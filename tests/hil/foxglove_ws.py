"""A small Foxglove WebSocket client on the `websockets` package (not smcd's server code):
the text ops serverInfo/advertise/subscribe and the binary MessageData op, as in Foxglove's
ws-protocol spec. foxglove-sdk >= 0.30 names the subprotocol `foxglove.sdk.v1`; older
servers `foxglove.websocket.v1`: the client offers both, as the Foxglove app does."""

from __future__ import annotations

import json
import struct
import time
from typing import Any

from websockets.sync.client import connect

SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
MESSAGE_DATA = 0x01
_HEADER = struct.Struct("<BIQ")  # opcode, subscription id, log time [ns]


class FoxgloveClient:
    def __init__(self, url: str, timeout: float = 10.0, max_queue: int = 16) -> None:
        """`max_queue` 1: once the caller stops reading, nothing more is taken off the
        socket (the client a server must survive)."""
        self.ws = connect(url, subprotocols=list(SUBPROTOCOLS), open_timeout=timeout,
                          max_queue=max_queue).__enter__()
        self.subprotocol = self.ws.subprotocol
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> advertised channel
        self._subs: dict[int, str] = {}
        self.messages: dict[str, list[tuple[int, Any]]] = {}  # topic -> (log time, payload)

    def _handle(self, m: str | bytes) -> None:
        if isinstance(m, str):
            op = json.loads(m)
            if op["op"] == "serverInfo":
                self.server_info = op
            elif op["op"] == "advertise":
                for ch in op["channels"]:
                    self.channels[ch["topic"]] = ch
            return
        opcode, sub, t_ns = _HEADER.unpack_from(m)
        if opcode == MESSAGE_DATA and sub in self._subs:
            topic = self._subs[sub]
            self.messages.setdefault(topic, []).append((t_ns, json.loads(m[_HEADER.size:])))

    def pump(self, until: Any, timeout: float) -> None:
        """Read until `until()` is true; TimeoutError after `timeout` seconds."""
        deadline = time.monotonic() + timeout
        while not until():
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"nothing satisfied {until} within {timeout} s")
            try:
                self._handle(self.ws.recv(timeout=min(left, 0.5)))
            except TimeoutError:
                continue

    def subscribe(self, topic: str, timeout: float = 20.0) -> dict[str, Any]:
        self.pump(lambda: topic in self.channels, timeout)
        ch = self.channels[topic]
        sub = len(self._subs) + 1
        self._subs[sub] = topic
        self.ws.send(json.dumps({"op": "subscribe",
                                 "subscriptions": [{"id": sub, "channelId": ch["id"]}]}))
        return ch

    def subscribe_confirmed(self, topic: str, attempts: int = 4,
                            wait: float = 5.0) -> dict[str, Any]:
        """Subscribe to `topic` and read until a message on it arrives, subscribing again
        (a new subscription id) if none comes within `wait`: on a loaded machine
        foxglove-sdk has refused a subscribe sent right after the advertise ("unknown
        channel"). Returns the channel; raises TimeoutError after `attempts`."""
        for _ in range(attempts):
            n = len(self.messages.get(topic, ()))
            ch = self.subscribe(topic)
            try:
                self.pump(lambda n=n: len(self.messages.get(topic, ())) > n, wait)
                return ch
            except TimeoutError:
                continue
        raise TimeoutError(f"no message on {topic} after {attempts} subscriptions")

    def collect(self, topic: str, n: int, timeout: float = 20.0) -> list[tuple[int, Any]]:
        self.pump(lambda: len(self.messages.get(topic, ())) >= n, timeout)
        return self.messages[topic]

    def close(self) -> None:
        self.ws.close()
