"""A run served live over the Foxglove WebSocket protocol (the ``foxglove-sdk`` server).

Fed from a `Watcher`'s polls, in the watcher's own loop (never from a Zenoh
callback): ``/world``, ``/fault`` and the robots' ``/robot/<id>/state`` under the
very channel names and JSON Schemas of the MCAP log (environment/recorder.py),
so one Foxglove layout serves a live run and its log; plus ``/status`` (about 8
a second; the last one carries the summary). The sdk's server speaks the
subprotocol ``foxglove.sdk.v1``; Foxglove and Lichtblick connect to
``ws://HOST:PORT``.
"""

from __future__ import annotations

import json
import time

from swarm.environment.log import records
from swarm.environment.log.recorder import schema_body, schema_name_for

DEFAULT_PORT = 8765  # Foxglove's own default
DEFAULT_BIND = f"127.0.0.1:{DEFAULT_PORT}"
LINGER_S = 0.5  # what clients may still be sent when the run ends
MAX_ADVERTISED_ROBOTS = 1000  # robots with higher ids get theirs when they first decide


class FoxgloveError(RuntimeError):
    """The WebSocket server could not start (the text says why and what to do)."""


class FoxgloveBridge:
    """A Foxglove WebSocket server on ``host:port`` (port 0: any free one) for one run."""

    def __init__(self, host: str, port: int, run_id: str):
        import foxglove

        self._foxglove = foxglove
        self.context = foxglove.Context()  # our own channels, not the sdk's global ones
        try:
            self.server = foxglove.start_server(
                name=f"swarm run {run_id}", host=host, port=port, context=self.context
            )
        except Exception as err:  # the sdk raises its own RuntimeError types
            raise FoxgloveError(
                f"cannot serve Foxglove on {host}:{port} ({err}): is the port in use? "
                "pick another with --foxglove HOST:PORT (port 0: any free one)"
            ) from None
        self.host = host
        self.channels: dict = {}
        self.sent = 0
        for topic in (records.WORLD, records.FAULT, "/status"):  # subscribable before the run
            self._channel(topic)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.server.port}"

    def _channel(self, topic: str):
        channel = self.channels.get(topic)
        if channel is None:
            name = schema_name_for(topic)
            schema = self._foxglove.Schema(name=name, encoding="jsonschema", data=schema_body(name))
            channel = self._foxglove.Channel(
                topic, schema=schema, message_encoding="json", context=self.context
            )
            self.channels[topic] = channel
        return channel

    def _log(self, topic: str, raw: bytes) -> None:
        self._channel(topic).log(raw, log_time=time.time_ns())
        self.sent += 1

    def feed(self, update) -> None:
        """Send what a `Watcher.poll` brought (checked already)."""
        for _, raw in update.worlds:
            self._log(records.WORLD, raw)
        for _, raw in update.faults:
            self._log(records.FAULT, raw)
        for robot, body in update.states:
            self._log(records.robot_topic(robot, "state"), json.dumps(body).encode())
        for body in update.statuses:
            self._log("/status", json.dumps(body).encode())
            # every robot's state channel, advertised before its first state (a client that
            # subscribes on an advertisement would miss the first ticks of a fast run)
            for robot in range(min(body["expected"], MAX_ADVERTISED_ROBOTS)):
                self._channel(records.robot_topic(robot, "state"))

    def close(self) -> None:
        # the server sends from its own queues; stopping at once would drop the last ticks
        time.sleep(LINGER_S)
        self.server.stop()
