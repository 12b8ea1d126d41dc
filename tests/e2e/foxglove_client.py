"""A test client of the Foxglove WebSocket protocol, written from the published spec
(foxglove/ws-protocol, docs/spec.md) with the `websockets` package.

It offers the subprotocols ``foxglove.sdk.v1`` (what the foxglove-sdk server speaks)
and ``foxglove.websocket.v1``, reads ``serverInfo`` and ``advertise``, subscribes to
topics by name, and decodes binary Message Data frames: opcode 0x01, uint32
subscription id, uint64 timestamp (little-endian), then the JSON payload.
"""

from __future__ import annotations

import contextlib
import json
import re
import struct
import threading
import time
from pathlib import Path

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


def url_in(path: Path, timeout_s: float = 60.0) -> str:
    """The ws:// URL a swarm command printed to ``path`` (its stderr file)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = re.search(r"Foxglove WebSocket at (ws://\S+)", path.read_text())
        if found:
            return found.group(1)
        time.sleep(0.05)
    raise AssertionError(f"no Foxglove URL in {path}: {path.read_text()[-2000:]}")


class FoxgloveClient:
    """Connects, subscribes to ``topics`` as they are advertised, and collects
    (topic, log time ns, decoded JSON) in a background thread."""

    def __init__(self, url: str, topics: list[str]):
        self._stack = contextlib.ExitStack()
        self.ws = self._stack.enter_context(
            connect(url, subprotocols=SUBPROTOCOLS, open_timeout=10)
        )
        self.topics = set(topics)
        self.server_info: dict | None = None
        self.channels: dict[str, dict] = {}  # topic -> advertised channel
        self._by_sub: dict[int, str] = {}
        self.messages: list[tuple[str, int, dict]] = []
        self.closed = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            while True:
                frame = self.ws.recv()
                if isinstance(frame, str):
                    self._control(json.loads(frame))
                elif frame[0] == MESSAGE_DATA:
                    sub, log_time = struct.unpack_from("<IQ", frame, 1)
                    self.messages.append((self._by_sub[sub], log_time, json.loads(frame[13:])))
        except ConnectionClosed:
            pass
        finally:
            self.closed.set()

    def _control(self, body: dict) -> None:
        if body["op"] == "serverInfo":
            self.server_info = body
        elif body["op"] == "advertise":
            wanted = []
            for channel in body["channels"]:
                self.channels[channel["topic"]] = channel
                if channel["topic"] in self.topics:
                    sub = len(self._by_sub) + 1
                    self._by_sub[sub] = channel["topic"]
                    wanted.append({"id": sub, "channelId": channel["id"]})
            if wanted:
                self.ws.send(json.dumps({"op": "subscribe", "subscriptions": wanted}))

    def subscribed(self, topics: list[str], timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not set(topics) <= set(self._by_sub.values()):
            assert time.monotonic() < deadline, f"not advertised: {topics} ({list(self.channels)})"
            time.sleep(0.02)

    def of(self, topic: str) -> list[dict]:
        return [body for t, _, body in list(self.messages) if t == topic]

    def close(self) -> None:
        self._stack.close()
        self._thread.join(5)
