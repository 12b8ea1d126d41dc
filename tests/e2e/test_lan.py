"""A lab LAN of three hosts: the environment on a, robots on a, b and c.

The hosts are network namespaces on one bridge (tests/lanhosts.py), made once
for this module and removed afterwards, even on failure; every process in them
is killed with them. Each test uses its own port.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest

from swarm.environment.wire import protocol as wire
from swarm.orchestrator.analysis.logread import TornLogWarning, iter_messages, read_metadata
from swarm.orchestrator.analysis.runlog import read_run, run_metadata
from swarm.orchestrator.analysis.traces import trace_differences
from tests.e2e.conftest import environments, live_worlds
from tests.lanhosts import LabHosts, unavailable

pytestmark = [pytest.mark.slow, pytest.mark.netns]
ROOT = Path(__file__).resolve().parents[2]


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
    analyzed = swarm.run("analyze", str(path), "--json", timeout=120)
    assert analyzed.returncode == 0, analyzed.stderr
    membership = json.loads(analyzed.stdout)["runs"][0]["membership"]
    assert membership["rejoins"] == 10 and membership["left"] == list(range(10, 20))
    assert membership["hosts"] == sorted(lab.addr.values())
    assert [e["event"] for e in membership["timeline"]["15"]] == ["join", "leave", "join"]
    assert not swarm.leftovers()


def test_one_percent_packet_loss_on_a_host_keeps_lockstep_equal(swarm, tmp_path, lab):
    if shutil.which("iptables") is None:
        pytest.skip("needs iptables (Debian package 'iptables') for real packet loss")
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


HELLO_OF_ANOTHER_VERSION = """
import sys, time, msgpack, zenoh
from swarm.environment.bus import session as bus
from swarm.environment.wire import protocol as wire
run, connect, wire_v, version = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
s = bus.open_session(bus.make_config("client", connect=[connect]))
token = s.liveliness().declare_token(wire.alive_key(run, 4))
inbox = bus.declare_fifo_subscriber(s, wire.to_robot_key(run, 4, "refuse"))
hello = dict(v=wire_v, robot=4, pid=1, host="old", version=version, nonce=77, address="",
             rejoin=False, restart="keep")
deadline = time.monotonic() + 20
while time.monotonic() < deadline:
    s.put(wire.robot_key(run, 4, "hello"), msgpack.packb(hello))
    for sample in bus.drain(inbox, 0.25):
        print(wire.Refuse.decode(sample.payload.to_bytes()).reason)
        sys.exit(0)
sys.exit(1)
"""


def test_wrong_flags_over_the_lan_get_a_clear_answer_at_once(swarm, tmp_path, lab):
    """Robots started before their environment; a stranger id, a wrong run id, another
    version and an id taken twice, each answered with its message and exit code."""
    logs = tmp_path / "logs"
    port, run = 7454, "flags"
    early = _robots(swarm, lab, "b", port, run, "0-2")  # before the environment exists
    time.sleep(3.0)
    up = _up(swarm, lab, port, run, logs, "--robots", "6", "--spawn", "0", "--join-timeout-s", "60", "--lockstep", "--loads", "30,30,30,30")  # fmt: skip

    stranger = swarm.wait(_robots(swarm, lab, "c", port, run, "9"), timeout=60)
    assert stranger.returncode == 4, stranger.stderr
    assert (
        "robot 9: the environment refused it: robot 9 is not in this run (ids 0..5)"
        in stranger.stderr
    )

    wrong = swarm.wait(_robots(swarm, lab, "c", port, "flgas", "3"), timeout=30)
    assert wrong.returncode == 5, wrong.stderr
    assert (
        "no environment for run 'flgas'" in wrong.stderr and "the runs there: flags" in wrong.stderr
    )

    for wire_v, version in ((2, "0.0.1"), (3, "9.9.9")):
        script = [*lab.exec_prefix("c"), sys.executable, "-c", HELLO_OF_ANOTHER_VERSION]
        said = subprocess.run(
            [*script, run, f"tcp/{lab.addr['a']}:{port}", str(wire_v), version],
            capture_output=True, text=True, timeout=60, cwd=ROOT,
        )  # fmt: skip
        assert said.returncode == 0, said.stderr[-2000:]
        assert "swarm 9.9.9" in said.stdout or "v2 (swarm 0.0.1)" in said.stdout, said.stdout
        assert wire.software_version() in said.stdout

    twins = _robots(swarm, lab, "c", port, run, "2-5")  # 2 is b's already
    done = swarm.wait(up, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads(done.stdout.strip().splitlines()[-1])["joins"] == 6
    assert swarm.wait(early, timeout=30).returncode == 0
    twin = swarm.wait(twins, timeout=30)
    assert twin.returncode == 4, twin.stderr
    assert "robot 2: the environment refused it: robot id 2 is taken by pid" in twin.stderr
    assert "give each host its own --ids" in twin.stderr
    hosts = {
        json.loads(v)["address"] for v in read_metadata(logs / f"{run}.mcap")["robots"].values()
    }
    assert hosts == {lab.addr["b"], lab.addr["c"]}  # neither host lost from the metadata
    assert not swarm.leftovers()


def test_a_join_timeout_names_the_missing_ids_and_the_log_is_never_overwritten(
    swarm, tmp_path, lab
):
    logs = tmp_path / "logs"
    args = ("--robots", "4", "--spawn", "1", "--join-timeout-s", "4")
    up = _up(swarm, lab, 7455, "late", logs, *args)
    one = _robots(swarm, lab, "b", 7455, "late", "1")
    first = swarm.wait(up, timeout=60)
    assert first.returncode == 4, first.stderr[-2000:]
    assert "only 2 of 4 robots joined within 4 s; missing ids 2-3" in first.stderr
    assert "swarm robot --ids 2-3" in first.stderr
    told = swarm.wait(one, timeout=30)  # not a normal end of run: it never started
    assert told.returncode == 5 and "the run did not start" in told.stderr, told.stderr
    again = swarm.wait(_up(swarm, lab, 7455, "late", logs, *args), timeout=60)  # the same id
    assert again.returncode == 2
    assert "exists already and is never overwritten" in again.stderr
    assert "--run-id late-2" in again.stderr
    for command in (("up", "--run-id", "lab 1"), ("robot", "--connect", "tcp/10.0.0.1:7447", "--ids", "1", "--run-id", "lab 1")):  # fmt: skip
        bad = swarm.run(*command, timeout=30)
        assert bad.returncode == 2 and "a run id uses letters, digits" in bad.stderr, bad.stderr
    assert not swarm.leftovers()


def test_robots_behind_a_router_per_host_run_as_if_direct(swarm, tmp_path, lab):
    """`swarm router` on b and c; their robots connect to it; the run equals the simulator,
    and `swarm doctor` through a router sees the run, its version and its robots."""
    logs = tmp_path / "logs"
    port, run = 7456, "routed"
    hub = f"tcp/{lab.addr['a']}:{port}"
    routers = [
        swarm.start("router", "--connect", hub, "--listen", "tcp/127.0.0.1:7448", netns=lab.ns[h])
        for h in ("b", "c")
    ]
    model = ("--robots", "6", "--spawn", "2", "--lockstep", "--loads", "30,30,30,30", "--seed", "2")
    up = _up(swarm, lab, port, run, logs, *model)
    local = "tcp/127.0.0.1:7448"
    deadline = time.monotonic() + 60
    while True:  # the router and the environment take a moment to start
        seen = swarm.wait(swarm.start("doctor", "--connect", local, "--run-id", run, netns=lab.ns["c"]), 60)  # fmt: skip
        if seen.returncode == 0 or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    b = swarm.start("robot", "--connect", local, "--run-id", run, "--ids", "2-3", netns=lab.ns["b"])
    c = swarm.start("robot", "--connect", local, "--run-id", run, "--ids", "4-5", netns=lab.ns["c"])
    done = swarm.wait(up, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads(done.stdout.strip().splitlines()[-1])["joins"] == 6
    for remote in (b, c):
        assert swarm.wait(remote, timeout=30).returncode == 0
    path = logs / f"{run}.mcap"
    _, cfg = run_metadata(path)
    assert trace_differences(path, cfg) == []
    assert f"run '{run}': swarm {wire.software_version()}, wire v{wire.VERSION}" in seen.stdout, seen.stdout  # fmt: skip
    assert f"run '{run}' is here" in seen.stdout and "robots in" in seen.stdout
    for r in routers:
        os.killpg(r.pid, signal.SIGINT)
        assert swarm.wait(r, timeout=30).returncode == 130
    assert not swarm.leftovers()


def test_doctor_names_the_usual_failures(swarm, tmp_path, lab):
    nobody = f"tcp/{lab.addr['a']}:7457"  # host a, nothing listening
    absent = "tcp/10.213.78.99:7447"  # on the lab's network, no such host
    refused = swarm.wait(swarm.start("doctor", "--connect", nobody, netns=lab.ns["b"]), 60)
    assert refused.returncode == 1 and "nothing listens on port 7457" in refused.stdout
    gone = swarm.wait(swarm.start("doctor", "--connect", absent, netns=lab.ns["b"]), 60)
    assert gone.returncode == 1, gone.stdout
    assert "no route to 10.213.78.99" in gone.stdout or "no answer from" in gone.stdout
    lab.lossy("c", 1.0) if shutil.which("iptables") else pytest.skip("needs iptables")
    try:  # a firewall that drops everything
        walled = swarm.wait(swarm.start("doctor", "--connect", nobody, netns=lab.ns["c"]), 60)
    finally:
        lab.lossless("c")
    assert walled.returncode == 1 and "a firewall drops the traffic" in walled.stdout
    free = swarm.wait(swarm.start("doctor", "--listen", f"{lab.addr['b']}:7457", netns=lab.ns["b"]), 30)  # fmt: skip
    assert free.returncode == 0 and "is free to listen on" in free.stdout, free.stdout
    foreign = swarm.wait(swarm.start("doctor", "--listen", f"{lab.addr['a']}:7457", netns=lab.ns["b"]), 30)  # fmt: skip
    assert foreign.returncode == 1 and "is not an address of this machine" in foreign.stdout
    assert not swarm.leftovers()


def test_a_killed_environment_is_resumed_and_the_run_counts_every_tick_once(swarm, tmp_path, lab):
    """SIGKILL on the environment mid-run; `swarm up --resume` carries on from its last
    checkpoint; robots on b and c wait and rejoin. Read as one run, the segments hold every
    tick once, conserve the loads, and still equal the simulator (lockstep)."""
    logs = tmp_path / "logs"
    port, run = 7458, "phoenix"
    lease = ("--lease-ms", "1000")
    model = ("--robots", "9", "--spawn", "3", "--lockstep", "--loads", "2500,2500,2500,2500")
    up = _up(swarm, lab, port, run, logs, *model, "--seed", "4", *lease)
    b = _robots(swarm, lab, "b", port, run, "3-5", *lease, "--give-up-s", "90")
    c = _robots(swarm, lab, "c", port, run, "6-8", *lease, "--give-up-s", "90")
    path = logs / f"{run}.mcap"
    deadline = time.monotonic() + 90
    while len(live_worlds(path)) < 150 or not _checkpoints(path):
        assert time.monotonic() < deadline and up.poll() is None, "the run did not start"
        time.sleep(0.1)
    env = environments(up.pid)
    assert len(env) == 1
    os.kill(env[0], signal.SIGKILL)
    first = swarm.wait(up, timeout=60)
    assert first.returncode == 1, first.stderr[-2000:]
    killed_at = len(live_worlds(path))
    resumed = swarm.start("up", "--resume", str(path), "--quiet", "--json", netns=lab.ns["a"])
    done = swarm.wait(resumed, timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    for remote in (b, c):
        assert swarm.wait(remote, timeout=30).returncode == 0  # they waited, and carried on
    segment = logs / f"{run}.r1.mcap"
    meta = read_metadata(segment)["run"]
    resumed_tick = json.loads(meta["resumed_tick"])
    assert resumed_tick < killed_at and json.loads(meta["segment"]) == 1
    merged = read_run(path)
    assert merged.segments == [str(path), str(segment)]
    ticks = [w["tick"] for w in merged.world]
    assert ticks == list(range(len(ticks))) and summary["cleared"]  # every tick once
    loads = [2500] * 4
    for w in merged.world:  # loads conserved across the resume
        loads = [x + a - d for x, a, d in zip(loads, w["arrivals"], w["work"], strict=True)]
        assert loads == w["loads"]
    _, cfg = run_metadata(path)
    assert trace_differences(path, cfg) == []
    rejoins = [f for f in _faults(segment, "join") if f.data["detail"].get("rejoin")]
    assert sorted(f.data["robot"] for f in rejoins) == list(range(3, 9))
    analyzed = swarm.run("analyze", str(logs), "--json", timeout=120)
    assert analyzed.returncode == 0, analyzed.stderr
    result = json.loads(analyzed.stdout)
    assert result["n"] == 1 and result["runs"][0]["ticks"] == len(ticks)  # one run, not two
    # the killed environment's log writer closed the file whole: readable, but no /summary
    killed = swarm.run("log", "verify", str(path), timeout=60)
    assert killed.returncode == 1 and "no /summary" in killed.stdout, killed.stdout
    assert "environment was killed" in killed.stdout, killed.stdout
    assert not swarm.leftovers()


def _checkpoints(path) -> list:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TornLogWarning)
        return list(iter_messages(path, topics="/checkpoint")) if path.exists() else []


def test_a_resumed_run_goes_on_without_the_robots_that_do_not_come_back(swarm, tmp_path, lab):
    logs = tmp_path / "logs"
    port, run = 7459, "partial"
    model = ("--robots", "4", "--spawn", "0", "--lockstep", "--loads", "1500,1500,1500,1500")
    up = _up(swarm, lab, port, run, logs, *model, "--join-timeout-s", "6", "--lease-ms", "1000")
    stay = _robots(swarm, lab, "b", port, run, "0-2", "--give-up-s", "90")
    quitter = _robots(swarm, lab, "c", port, run, "3", "--give-up-s", "1")
    path = logs / f"{run}.mcap"
    deadline = time.monotonic() + 90
    while len(live_worlds(path)) < 100 or not _checkpoints(path):
        assert time.monotonic() < deadline and up.poll() is None, "the run did not start"
        time.sleep(0.1)
    env = environments(up.pid)
    os.kill(env[0], signal.SIGKILL)
    swarm.wait(up, timeout=60)
    gave_up = swarm.wait(quitter, timeout=60)
    assert gave_up.returncode == 5 and "(--give-up-s)" in gave_up.stderr
    resumed = swarm.start("up", "--resume", str(path), "--quiet", "--json", netns=lab.ns["a"])
    done = swarm.wait(resumed, timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads(done.stdout.strip().splitlines()[-1])["cleared"]
    assert swarm.wait(stay, timeout=30).returncode == 0
    leaves = [f.data for f in _faults(logs / f"{run}.r1.mcap", "leave")]
    assert [(f["robot"], f["detail"]["reason"]) for f in leaves] == [
        (3, "did not come back after the resume")
    ]
    merged = read_run(path)
    assert [w["tick"] for w in merged.world] == list(range(len(merged.world)))
    assert merged.world[-1]["alive"] == 3
    assert not swarm.leftovers()
