"""Watching a run on the bus: a Zenoh client on the run's watcher topics, and its rich view.

A watcher is just another Zenoh client. It subscribes to ``swarm/<run>/status``
(about 8 a second: the loads, robots per task and counters), ``swarm/<run>/fault``
and the environment's liveliness token ``swarm/<run>/alive/env``; for a Foxglove
bridge also to every tick's ``swarm/<run>/world`` and the robots' choices (the
states they decided with). Every subscriber is a RingChannel, drained by the
caller's loop (`Watcher.poll`): Zenoh's threads only store samples, a slow watcher
loses its oldest samples rather than slowing the run, and nothing from the bus
is believed before it is checked.
"""

from __future__ import annotations

import collections
import json
import math
import time
from dataclasses import dataclass, field

import zenoh
from rich.console import Group
from rich.table import Table
from rich.text import Text

from swarm.environment.bus import session as bus
from swarm.environment.log import records
from swarm.environment.wire import protocol as wire

PHASES = ("waiting", "running", "done")
SHOWN_FAULTS = 5


@dataclass
class Update:
    """What arrived since the last poll, checked: JSON bodies (and their raw bytes)."""

    statuses: list[dict] = field(default_factory=list)
    worlds: list[tuple[dict, bytes]] = field(default_factory=list)
    faults: list[tuple[dict, bytes]] = field(default_factory=list)
    states: list[tuple[int, dict]] = field(default_factory=list)  # (robot, /robot/<id>/state)


def _ints(x) -> bool:
    return isinstance(x, list) and all(isinstance(v, int) and not isinstance(v, bool) for v in x)


def _int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def check_status(body) -> bool:
    return (
        isinstance(body, dict)
        and body.get("phase") in PHASES
        and all(_int(body.get(k)) for k in ("tick", "alive", "expected"))
        and _ints(body.get("loads"))
        and _ints(body.get("robots_on", []))
        and isinstance(body.get("summary", {}), dict)
    )


def check_world(body) -> bool:
    keys = ("loads", "robots_on", "arrivals")
    return (
        isinstance(body, dict) and _int(body.get("tick")) and all(_ints(body.get(k)) for k in keys)
    )


def check_fault(body) -> bool:
    return (
        isinstance(body, dict)
        and _int(body.get("tick"))
        and isinstance(body.get("kind"), str)
        and (body.get("robot") is None or _int(body.get("robot")))
    )


class Watcher:
    """A client session on one run's watcher topics; `poll` from one thread."""

    def __init__(
        self,
        connect: str,
        run_id: str,
        hub_alive=lambda: True,
        timeout_s: float = 30.0,
        *,
        worlds: bool = False,
        robots: bool = False,
        tls=None,
    ):
        self.run_id = run_id
        self.session = _connect(connect, hub_alive, timeout_s, tls)
        topics = {"status": 64, "fault": 4096} | ({"world": 4096} if worlds else {})
        self._subs = {
            topic: bus.declare_ring_subscriber(self.session, wire.topic_key(run_id, topic), size)
            for topic, size in topics.items()
        }
        if robots:
            key = wire.robot_key(run_id, "*", "choice")
            self._subs["choice"] = bus.declare_ring_subscriber(self.session, key, 16384)
        self._alive = bus.declare_liveliness_subscriber(
            self.session, wire.alive_key(run_id, "env"), history=True
        )
        self.status: dict | None = None
        self.env_present: bool | None = None  # None: not seen yet; False: seen, and gone
        self.recent_faults: collections.deque = collections.deque(maxlen=SHOWN_FAULTS)
        self.fault_counts: collections.Counter = collections.Counter()
        self.refused = 0  # samples that were not what their key promised
        self.top_load = 1
        self._rate: list[tuple[float, int]] = []

    def poll(self) -> Update:
        """Everything queued since the last poll, checked; updates the latest status."""
        update = Update()
        for sample in self._alive.take_queued([]):
            self.env_present = sample.kind == zenoh.SampleKind.PUT
        for topic, sub in self._subs.items():
            for sample in sub.take_queued([]):
                self._take(topic, sample, update)
        return update

    def _take(self, topic: str, sample, update: Update) -> None:
        raw = sample.payload.to_bytes()
        if topic == "choice":
            self._take_choice(str(sample.key_expr), raw, update)
            return
        try:
            body = json.loads(raw)
        except ValueError:
            body = None
        if topic == "status" and check_status(body):
            self.status = body
            self.top_load = max(self.top_load, *body["loads"], 1)
            update.statuses.append(body)
        elif topic == "world" and check_world(body):
            update.worlds.append((body, raw))
        elif topic == "fault" and check_fault(body):
            self.recent_faults.append(body)
            self.fault_counts[body["kind"]] += 1
            update.faults.append((body, raw))
        else:
            self.refused += 1

    def _take_choice(self, key: str, raw: bytes, update: Update) -> None:
        name = (self.status or {}).get("state_name")  # the policy's name for its state
        try:
            robot, _, msg = wire.decode_from_robot(key, raw)
        except wire.ProtocolError:
            self.refused += 1
            return
        if isinstance(name, str) and name.isidentifier():
            update.states.append((robot, records.state(msg.tick, name, msg.state)))

    def tick_rate(self, tick: int) -> float:
        now = time.monotonic()
        self._rate.append((now, tick))
        self._rate = [(t, k) for t, k in self._rate if now - t <= 2.0]
        (t0, k0), (t1, k1) = self._rate[0], self._rate[-1]
        return (k1 - k0) / (t1 - t0) if t1 > t0 else 0.0

    def close(self) -> None:
        bus.close_all([*self._subs.values(), self._alive])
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


def _fault_line(f: dict, width: int = 72) -> str:
    """One fault on one line (cut, not wrapped: the view must keep its height)."""
    who = "" if f.get("robot") is None else f" robot {f['robot']}"
    detail = f.get("detail")
    what = ""
    if isinstance(detail, dict):
        what = ", ".join(f"{k} {v}" for k, v in detail.items() if k not in ("key", "state"))
    return (f"tick {f['tick']}: {f['kind']}{who}" + (f" ({what})" if what else ""))[:width]


def _host_line(host, robots: int) -> Text | None:
    """The host's live verdict in words, when the machine is not keeping the time asked
    (swarm.environment.hub.host); None otherwise, or for anything not a verdict."""
    if not isinstance(host, dict) or host.get("kept_up") is not False:
        return None
    asked, p50, suggest = (host.get(k) for k in ("tick_ms_asked", "tick_ms_p50", "suggest_tick_ms"))
    numbers = (asked, p50, suggest)
    if not all(isinstance(x, int | float) and math.isfinite(x) for x in numbers):
        return None
    return Text(
        f"this machine cannot keep {robots} robots at --tick-ms {asked:g}: ticks are "
        f"{p50:.0f} ms; try --tick-ms {suggest:g} or fewer robots",
        style="red",
    )


def render(title: str, watcher: Watcher, rate: float, waiting: str = "starting...") -> Group:
    """The live view: loads and robots per task, tick rate, membership, messages, faults."""
    header = Text(title, style="bold")
    status = watcher.status
    if status is None:
        return Group(header, Text(waiting))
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
    on = status.get("robots_on") or [0] * len(loads)
    for j, (load, n) in enumerate(zip(loads, on, strict=False)):
        bar = "█" * int(round(30 * load / watcher.top_load))
        table.add_row(str(j), str(load), str(n), Text(bar, style="cyan"))
    c = collections.defaultdict(int, {k: v for k, v in status.items() if _int(v)})
    lines = [
        f"tick {status['tick']}   {rate:6.1f} ticks/s   {status['phase']}",
        f"robots alive {c['alive']}/{c['expected']}   joins {c['joins']}   "
        f"leaves {c['leaves']}   crashes {c['crashes']}",
        f"messages: obs {c['obs_sent']}   in time {c['choices_in_time']}   late "
        f"{c['choices_late']}   dropped {c['choices_dropped']}",
        f"          lost {c['lost_obs'] + c['lost_choices']}   delayed {c['delayed']}   "
        f"rejected {c['rejected']}",
    ]
    parts = [header, table, *map(Text, lines)]
    if (host := _host_line(status.get("host"), c["alive"])) is not None:
        parts.append(host)
    if watcher.fault_counts:
        counts = ", ".join(f"{k} {v}" for k, v in sorted(watcher.fault_counts.items()))
        parts.append(Text(f"faults: {counts}", style="yellow"))
        parts += [Text("  " + _fault_line(f)) for f in watcher.recent_faults]
    return Group(*parts)
