"""`swarm watch` and Foxglove live: real runs, real watcher processes, a real WebSocket client."""

from __future__ import annotations

import json
import os
import pty
import re
import threading
import time

import pytest

from swarm.environment.bus import session as bus
from swarm.environment.log.recorder import schema_body
from swarm.orchestrator.analysis.logread import iter_messages
from swarm.orchestrator.analysis.traces import trace_differences
from tests.e2e.conftest import live_worlds
from tests.e2e.foxglove_client import SUBPROTOCOLS, FoxgloveClient, url_in
from tests.e2e.test_up import config

pytestmark = pytest.mark.slow
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b[()][A-Za-z0-9]|\r")


class Terminal:
    """A pseudo-terminal for a command's stdout (so rich draws its live view), read as it goes."""

    def __init__(self) -> None:
        self.master, self.slave = pty.openpty()
        self.chunks: list[bytes] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while True:
            try:
                data = os.read(self.master, 65536)
            except OSError:  # EIO: every writer has closed its end
                return
            if not data:
                return
            self.chunks.append(data)

    def started(self) -> None:
        os.close(self.slave)  # the child holds its own copy

    def text(self) -> str:
        self._reader.join(10)
        os.close(self.master)
        return ANSI.sub("", b"".join(self.chunks).decode(errors="replace"))


def _the_logs_worlds(live: list[dict], logged: list[dict]) -> None:
    """Every world a Foxglove client got live is the log's, in order and whole. The hub's
    sends to watchers drop rather than wait (a watcher must never stall the tick), so on a
    host short of CPU one may be missed: a couple at most."""
    by_tick = {w["tick"]: w for w in logged}
    ticks = [w["tick"] for w in live]
    assert ticks == sorted(set(ticks)) and all(by_tick.get(w["tick"]) == w for w in live)
    assert len(logged) - len(live) <= 2, (ticks, len(logged))


def _wait_for(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def test_watchers_before_and_after_the_start_show_the_run_and_its_summary(swarm, tmp_path):
    port = bus.free_tcp_port()
    hub = ("--connect", f"tcp/127.0.0.1:{port}", "--run-id", "w")
    term = Terminal()
    live = swarm.start("watch", *hub, stdout=term.slave, env={"COLUMNS": "100", "TERM": "xterm"})
    term.started()
    as_json = swarm.start("watch", *hub, "--json")
    time.sleep(1.0)  # both are waiting for a hub that is not there yet
    assert live.poll() is None and as_json.poll() is None
    up = swarm.start(
        "up",
        *("--robots", "6", "--loads", "150,150,150,150", "--tick-ms", "40", "--crash", "1@30"),
        *("--listen", f"127.0.0.1:{port}", "--run-id", "w", "--json", "--log-dir", "logs"),
    )
    log = tmp_path / "logs" / "w.mcap"
    _wait_for(lambda: len(live_worlds(log)) >= 10, 60, "the run to begin")
    after = swarm.start("watch", *hub)
    summary = json.loads(swarm.wait(up).stdout.strip().splitlines()[-1])
    assert summary["cleared"] and summary["crashes"] == 1
    makespan = summary["makespan"]
    for proc in (live, as_json, after):
        done = swarm.wait(proc, timeout=60)
        assert done.returncode == 0, done.stderr
    said = (tmp_path / "swarm-1.err").read_text()  # the --json one's stderr; stdout is JSON only
    assert f"waiting for run w at tcp/127.0.0.1:{port}" in said and "connected to" in said

    screen = term.text()  # the rich view: tasks, loads, the crash as it happened, then the summary
    assert f"waiting for run w at tcp/127.0.0.1:{port}" in screen
    assert "swarm watch — run w" in screen and "robots on" in screen and "ticks/s" in screen
    assert "faults: crash 1" in screen and "crash robot" in screen
    assert "swarm watch: run w" in screen and f"{makespan} ticks" in screen
    assert "optimum (oracle)" in screen

    text = swarm.wait(after).stdout  # no terminal: a line a second, then the summary
    assert re.search(r"run w: running: tick \d+, [\d.]+ ticks/s, robots [56]/6", text), text
    assert f"{makespan} ticks" in text.split("swarm watch: run w")[1]

    records = [json.loads(line) for line in swarm.wait(as_json).stdout.splitlines()]
    ticks = [r["tick"] for r in records]
    assert ticks == sorted(ticks) and ticks[-1] > ticks[0] and len(set(ticks)) > 10
    assert records[0]["phase"] in ("waiting", "running") and records[-1]["phase"] == "done"
    assert {r["phase"] for r in records[1:-1]} <= {"waiting", "running"}
    assert records[-1]["summary"]["makespan"] == makespan
    assert all(r["run_id"] == "w" and len(r["loads"]) == 4 for r in records)
    assert not swarm.leftovers()


def test_foxglove_serves_a_lockstep_run_live_as_its_log_has_it(swarm, tmp_path):
    port = bus.free_tcp_port()
    up = swarm.start(
        "up",
        *("--robots", "6", "--spawn", "0", "--lockstep", "--seed", "5", "--noise", "0.05"),
        *("--loads", "40,30,20,50", "--max-ticks", "400", "--foxglove", "127.0.0.1:0"),
        *("--listen", f"127.0.0.1:{port}", "--run-id", "fx", "--json", "--log-dir", "logs"),
    )
    client = FoxgloveClient(url_in(tmp_path / "swarm-0.err"), ["/world", "/status", "/fault"])
    try:
        assert client.ws.subprotocol in SUBPROTOCOLS
        client.subscribed(["/world", "/status", "/fault"])
        client.topics.add("/robot/0/state")  # advertised once robot 0 has decided
        swarm.start("robot", "--connect", f"tcp/127.0.0.1:{port}", "--run-id", "fx", "--ids", "0-5")
        done = swarm.wait(up)
        assert done.returncode == 0, done.stderr
        _wait_for(client.closed.is_set, 20, "the server to close at the end of the run")
    finally:
        client.close()
    log = tmp_path / "logs" / "fx.mcap"
    logged = [m.data for m in iter_messages(log, topics="/world")]
    _the_logs_worlds(client.of("/world"), logged)
    assert logged[-1]["loads"] == [0, 0, 0, 0]
    world = client.channels["/world"]
    assert (world["schemaName"], world["encoding"], world["schemaEncoding"]) == (
        "swarm.World",
        "json",
        "jsonschema",
    )
    assert world["schema"].encode() == schema_body("swarm.World")
    states = {m.data["tick"]: m.data for m in iter_messages(log, topics="/robot/0/state")}
    live_states = client.of("/robot/0/state")
    assert live_states and all(states[s["tick"]] == s for s in live_states)
    faults = client.of("/fault")
    assert [f["kind"] for f in faults] == ["join"] * 6
    statuses = client.of("/status")
    assert statuses[-1]["phase"] == "done" and statuses[-1]["summary"]["makespan"] == len(logged)
    cfg = config("threshold", "max", 6, 5, loads=(40, 30, 20, 50), noise=0.05, max_ticks=400)
    assert trace_differences(log, cfg) == []  # a watcher and a WebSocket change nothing
    assert not swarm.leftovers()


def test_watch_serves_foxglove_for_a_run_it_did_not_start(swarm, tmp_path):
    port = bus.free_tcp_port()
    hub = ("--connect", f"tcp/127.0.0.1:{port}", "--run-id", "wf")
    up = swarm.start(
        "up",
        *("--robots", "4", "--spawn", "0", "--loads", "30,30,30,30", "--tick-ms", "10"),
        *("--listen", f"127.0.0.1:{port}", "--run-id", "wf", "--quiet", "--log-dir", "logs"),
    )
    watcher = swarm.start("watch", *hub, "--json", "--foxglove", "127.0.0.1:0")
    client = FoxgloveClient(url_in(tmp_path / "swarm-1.err"), ["/world", "/status"])
    try:
        client.subscribed(["/world", "/status"])
        swarm.start("robot", *hub, "--ids", "0-3")
        assert swarm.wait(up).returncode == 0
        assert swarm.wait(watcher).returncode == 0
    finally:
        client.close()
    logged = [m.data for m in iter_messages(tmp_path / "logs" / "wf.mcap", topics="/world")]
    _the_logs_worlds(client.of("/world"), logged)
    assert client.of("/status")[-1]["phase"] == "done"
    assert not swarm.leftovers()


def test_bad_watch_options_are_one_line(swarm, tmp_path):
    cases = [
        (("watch", "--connect", "localhost", "--run-id", "x"), "--connect", 2),
        (("watch", "--connect", "tcp/127.0.0.1:1", "--run-id", "a b"), "--run-id", 2),
        (("watch", "--connect", "tcp/127.0.0.1:1", "--run-id", "x", "--foxglove", "x"), "HOST", 2),
        (("watch", "--connect", "tcp/127.0.0.1:1", "--run-id", "x", "--wait-s", "1"), "no hub", 1),
    ]
    for args, needle, code in cases:
        done = swarm.run(*args)
        assert done.returncode == code, (args, done.stderr)
        lines = [line for line in done.stderr.splitlines() if "waiting for run" not in line]
        assert len(lines) == 1 and needle in lines[0], done.stderr
    busy = swarm.start("up", "--robots", "2", "--spawn", "0", "--foxglove", "127.0.0.1:0")
    taken = url_in(tmp_path / f"swarm-{len(cases)}.err").rsplit(":", 1)[1]
    done = swarm.run("up", "--robots", "2", "--foxglove", f"127.0.0.1:{taken}", "--log-dir", "l2")
    assert done.returncode == 2 and "--foxglove" in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    busy.kill()
