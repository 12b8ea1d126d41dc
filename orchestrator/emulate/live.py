"""Watching a run on the bus: the latest status message, drawn with rich.

A watcher is just another Zenoh client: it subscribes to ``swarm/<run>/status``
(about 8 a second, with the loads and robots per task; not every tick's
``/world``, which would cost the run a message a tick) and keeps the latest (the callbacks only
store bytes; decoding and drawing happen in the caller's loop).
"""

from __future__ import annotations

import json
import time

from rich.console import Group
from rich.table import Table
from rich.text import Text

from environment import bus
from environment import protocol as wire


class Watcher:
    def __init__(
        self, connect: str, run_id: str, hub_alive=lambda: True, timeout_s: float = 30.0, tls=None
    ):
        self.session = _connect(connect, hub_alive, timeout_s, tls)
        self.latest: dict[str, bytes] = {}
        self._subs = [
            self.session.declare_subscriber(wire.topic_key(run_id, topic), self._keeper(topic))
            for topic in ("status",)
        ]
        self._rate: list[tuple[float, int]] = []

    def _keeper(self, topic: str):  # a Zenoh callback: store the bytes, nothing more
        def keep(sample) -> None:
            self.latest[topic] = sample.payload.to_bytes()

        return keep

    def get(self, topic: str) -> dict | None:
        raw = self.latest.get(topic)
        return None if raw is None else json.loads(raw)

    def tick_rate(self, tick: int) -> float:
        now = time.monotonic()
        self._rate.append((now, tick))
        self._rate = [(t, k) for t, k in self._rate if now - t <= 2.0]
        (t0, k0), (t1, k1) = self._rate[0], self._rate[-1]
        return (k1 - k0) / (t1 - t0) if t1 > t0 else 0.0

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        self.session.close()


def _connect(connect: str, hub_alive, timeout_s: float, tls=None):
    """A client session to the hub, retried while the hub's process is alive (``tls``: the
    watcher's certificate, in a secure run)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            config = bus.make_config("client", connect=[connect], tls=tls)
            return bus.open_session(config, timeout_s=0.5)
        except bus.BusError:
            if not hub_alive() or time.monotonic() > deadline:
                raise


def render(run_id: str, status: dict | None, rate: float, initial: list[int]) -> Group:
    header = Text(f"swarm up — run {run_id}", style="bold")
    if status is None:
        return Group(header, Text("starting the environment..."))
    if status["phase"] == "waiting":
        return Group(
            header, Text(f"waiting for robots: {status['alive']}/{status['expected']} joined")
        )
    table = Table(show_header=True, header_style="bold", expand=False)
    table.add_column("task")
    table.add_column("load", justify="right")
    table.add_column("robots on", justify="right")
    table.add_column("", min_width=30)
    loads = status["loads"]
    on = status.get("robots_on", [0] * len(loads))
    top = max(max(initial, default=1), max(loads, default=1), 1)
    for j, (load, n) in enumerate(zip(loads, on, strict=False)):
        bar = "█" * int(round(30 * load / top))
        table.add_row(str(j), str(load), str(n), Text(bar, style="cyan"))
    line = Text(
        f"tick {status['tick']}   {rate:6.1f} ticks/s   alive {status['alive']}/{status['expected']}   "
        f"lost {status['lost_obs'] + status['lost_choices']}   late {status['choices_late']}   "
        f"dropped {status['choices_dropped']}   rejected {status['rejected']}   crashes {status['crashes']}"
    )
    return Group(header, table, line)
