"""A lab LAN of three hosts: the environment on a, robots on a, b and c.

The hosts are network namespaces on one bridge (tests/lanhosts.py), made once
for this module and removed afterwards, even on failure; every process in them
is killed with them. Each test uses its own port.
"""

from __future__ import annotations

import json
import os
import signal
import time
import warnings

import pytest

from orchestrator.analysis.conformance import trace_differences
from orchestrator.analysis.logread import TornLogWarning, iter_messages, read_metadata
from orchestrator.analysis.runlog import run_metadata
from tests.e2e.conftest import live_worlds
from tests.lanhosts import LabHosts, unavailable

pytestmark = [pytest.mark.slow, pytest.mark.netns]


@pytest.fixture(scope="module")
def lab():
    why = unavailable()
    if why:
        pytest.skip(why)
    with LabHosts(3) as hosts:
        yield hosts


def _up(swarm, lab, port: int, run: str, logs, *args: str):
    return swarm.start(
        "up", "--listen", f"{lab.addr['a']}:{port}", "--run-id", run, "--log-dir", str(logs),
        "--quiet", "--json", *args, netns=lab.ns["a"],
    )  # fmt: skip


def _robots(swarm, lab, host: str, port: int, run: str, ids: str, *args: str):
    connect = f"tcp/{lab.addr['a']}:{port}"
    return swarm.start(
        "robot", "--connect", connect, "--run-id", run, "--ids", ids, *args, netns=lab.ns[host]
    )


def _faults(path, kind: str) -> list:
    """The /fault records of ``kind``, from a log that may still be written (torn till then)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TornLogWarning)
        return [m for m in iter_messages(path, topics="/fault") if m.data["kind"] == kind]


def test_lockstep_over_three_hosts_equals_the_simulator(swarm, tmp_path, lab):
    logs = tmp_path / "logs"
    model = ("--robots", "9", "--lockstep", "--loads", "40,40,40,40", "--seed", "5")
    up = _up(swarm, lab, 7451, "three", logs, *model, "--spawn", "3")
    b = _robots(swarm, lab, "b", 7451, "three", "3-5")
    c = _robots(swarm, lab, "c", 7451, "three", "6-8")
    done = swarm.wait(up, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["cleared"] and summary["joins"] == 9 and summary["rejected"] == 0
    for remote in (b, c):
        assert swarm.wait(remote, timeout=30).returncode == 0  # a normal end of run
    path = logs / "three.mcap"
    _, cfg = run_metadata(path)
    assert trace_differences(path, cfg) == []
    robots = json.loads(read_metadata(path)["robots"]["3"])
    assert robots["address"] == lab.addr["b"] and robots["timeline"][0]["event"] == "join"
    assert not swarm.leftovers()


def test_a_cut_host_costs_its_robots_and_they_rejoin(swarm, tmp_path, lab):
    """Host b (10 of 30 robots) is cut for 4 s: its 10 are logged gone within 2 s, nobody
    else is, the hub never stops ticking; restored, the 10 rejoin and count again."""
    logs = tmp_path / "logs"
    path = logs / "cut.mcap"
    lease = ("--lease-ms", "1000")
    model = ("--robots", "30", "--spawn", "10", "--tick-ms", "20", "--max-ticks", "100000")
    up = _up(swarm, lab, 7452, "cut", logs, *model, "--arrivals", "3", "--arrival-decay", "0", *lease)  # fmt: skip
    b = _robots(swarm, lab, "b", 7452, "cut", "10-19", *lease)
    c = _robots(swarm, lab, "c", 7452, "cut", "20-29", *lease)
    deadline = time.monotonic() + 90
    while len(live_worlds(path)) < 50:
        assert time.monotonic() < deadline and up.poll() is None, "the run did not start"
        time.sleep(0.2)
    cut_ns = time.time_ns()
    lab.cut("b")
    try:
        time.sleep(4.0)
    finally:
        lab.restore("b")
    restored_ns = time.time_ns()
    deadline = time.monotonic() + 60
    while sum(f.data["detail"].get("rejoin", False) for f in _faults(path, "join")) < 10:
        assert time.monotonic() < deadline, "the cut robots never rejoined"
        time.sleep(0.5)
    time.sleep(2.0)  # some ticks with them back
    os.killpg(up.pid, signal.SIGINT)
    assert swarm.wait(up, timeout=60).returncode == 130
    for remote in (b, c):
        assert swarm.wait(remote, timeout=30).returncode == 0  # told to stop: a normal end

    leaves = _faults(path, "leave")
    assert sorted(f.data["robot"] for f in leaves) == list(range(10, 20)), "only b's robots left"
    gone_s = [(f.log_time_ns - cut_ns) / 1e9 for f in leaves]
    assert max(gone_s) < 2.0, gone_s
    times = [m.log_time_ns for m in iter_messages(path, topics="/world")]
    after = [t for t in times if t >= cut_ns]
    assert max(b - a for a, b in zip(after, after[1:], strict=False)) < 1.5e9
    rejoins = [f for f in _faults(path, "join") if f.data["detail"].get("rejoin")]
    assert sorted(f.data["robot"] for f in rejoins) == list(range(10, 20))
    assert all(
        f.log_time_ns > restored_ns and f.data["detail"]["restart"] == "keep" for f in rejoins
    )
    back = max(f.data["tick"] for f in rejoins)
    for robot in range(10, 20):
        counted = [
            m.data for m in iter_messages(path, topics=f"/robot/{robot}/choice")
            if m.data["in_time"] or m.data.get("late")
        ]  # fmt: skip
        assert any(c["counted_tick"] > back for c in counted), f"robot {robot} never counted again"
    timeline = json.loads(read_metadata(path)["robots"]["15"])["timeline"]
    assert [e["event"] for e in timeline] == ["join", "leave", "join"]
    assert timeline[2]["rejoin"] and timeline[0]["address"] == lab.addr["b"]
    assert not swarm.leftovers()


def test_one_percent_packet_loss_on_a_host_keeps_lockstep_equal(swarm, tmp_path, lab):
    logs = tmp_path / "logs"
    lab.lossy("c", 0.01)
    try:
        model = ("--robots", "6", "--lockstep", "--loads", "30,30,30,30", "--seed", "8")
        up = _up(swarm, lab, 7453, "lossy", logs, *model, "--spawn", "3", "--timeout-ms", "20000")
        c = _robots(swarm, lab, "c", 7453, "lossy", "3-5")
        done = swarm.wait(up, timeout=180)
        assert done.returncode == 0, done.stderr[-3000:]
        assert swarm.wait(c, timeout=30).returncode == 0
    finally:
        lab.lossless("c")
    path = logs / "lossy.mcap"
    _, cfg = run_metadata(path)
    assert trace_differences(path, cfg) == []
    assert not swarm.leftovers()
