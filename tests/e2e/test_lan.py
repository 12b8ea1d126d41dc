"""Several machines on a LAN: the environment on one host, robots on another.

The hosts are network namespaces this test creates (joined by a veth pair, on
addresses that exist only inside them) and removes afterwards, even on failure.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time
import uuid

import pytest

from orchestrator.analysis.logread import iter_messages
from tests.e2e.conftest import live_worlds

pytestmark = [pytest.mark.slow, pytest.mark.netns]

HUB_ADDR, ROBOT_ADDR = "10.213.77.1", "10.213.77.2"


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@pytest.fixture
def two_hosts():
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("needs root and iproute2 to make network namespaces")
    tag = uuid.uuid4().hex[:6]
    hub, robots = f"swarm-hub-{tag}", f"swarm-bots-{tag}"
    made: list[str] = []
    try:
        for ns in (hub, robots):
            try:
                _ip("netns", "add", ns)
            except subprocess.CalledProcessError as err:
                pytest.skip(f"cannot make a network namespace here: {err.stderr.strip()}")
            made.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        _ip(
            "link",
            "add",
            f"vh{tag}",
            "netns",
            hub,
            "type",
            "veth",
            "peer",
            "name",
            f"vr{tag}",
            "netns",
            robots,
        )
        _ip("-n", hub, "addr", "add", f"{HUB_ADDR}/30", "dev", f"vh{tag}")
        _ip("-n", robots, "addr", "add", f"{ROBOT_ADDR}/30", "dev", f"vr{tag}")
        _ip("-n", hub, "link", "set", f"vh{tag}", "up")
        _ip("-n", robots, "link", "set", f"vr{tag}", "up")
        yield hub, robots, f"vr{tag}"
    finally:
        for ns in made:
            pids = subprocess.run(
                ["ip", "netns", "pids", ns], capture_output=True, text=True
            ).stdout.split()
            for pid in pids:
                subprocess.run(["kill", "-9", pid], capture_output=True)
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def test_robots_on_another_host_join_over_tcp(swarm, tmp_path, two_hosts):
    hub, robots, _ = two_hosts
    logs = tmp_path / "logs"
    up = swarm.start(
        "up",
        "--robots",
        "6",
        "--spawn",
        "2",
        "--listen",
        f"{HUB_ADDR}:7447",
        "--run-id",
        "lan",
        "--log-dir",
        str(logs),
        "--quiet",
        "--json",
        "--lockstep",
        "--loads",
        "20,20,20,20",
        "--join-timeout-s",
        "60",
        netns=hub,
    )
    remote = swarm.start(
        "robot",
        "--connect",
        f"tcp/{HUB_ADDR}:7447",
        "--run-id",
        "lan",
        "--ids",
        "2-5",
        netns=robots,
    )
    done = swarm.wait(up, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["cleared"] and summary["joins"] == 6 and summary["rejected"] == 0
    robots_done = swarm.wait(remote, timeout=30)
    assert robots_done.returncode == 0, robots_done.stderr[-2000:]
    joins = [
        m.data
        for m in iter_messages(logs / "lan.mcap", topics="/fault")
        if m.data["kind"] == "join"
    ]
    assert sorted(j["robot"] for j in joins) == list(range(6))
    assert not swarm.leftovers()


def test_a_cut_link_is_seen_and_the_run_goes_on(swarm, tmp_path, two_hosts):
    """`ip link set down` on the robots' host: the hub keeps ticking and logs them gone.

    Measured here with --lease-ms 1000: two of the three robots are seen gone after 1.0 s,
    the third after ~11 s (as with Zenoh's default 10 s lease); the bound below allows that.
    """
    hub, robots, link = two_hosts
    logs = tmp_path / "logs"
    path = logs / "cut.mcap"
    up = swarm.start(
        "up",
        "--robots",
        "3",
        "--spawn",
        "0",
        "--listen",
        f"{HUB_ADDR}:7447",
        "--run-id",
        "cut",
        "--log-dir",
        str(logs),
        "--quiet",
        "--json",
        "--tick-ms",
        "20",
        "--max-ticks",
        "100000",
        "--arrivals",
        "3",
        "--arrival-decay",
        "0",
        "--lease-ms",
        "1000",
        netns=hub,
    )
    remote = swarm.start(
        "robot",
        "--connect",
        f"tcp/{HUB_ADDR}:7447",
        "--run-id",
        "cut",
        "--ids",
        "0-2",
        "--lease-ms",
        "1000",
        netns=robots,
    )

    deadline = time.monotonic() + 60
    while len(live_worlds(path)) < 30:
        assert time.monotonic() < deadline and up.poll() is None, "the run did not start"
        time.sleep(0.2)
    _ip("-n", robots, "link", "set", link, "down")
    cut_tick = len(live_worlds(path))
    deadline = time.monotonic() + 40
    while live_worlds(path)[-1]["alive"] > 0:
        assert time.monotonic() < deadline, "the cut link was never noticed"
        time.sleep(0.2)
    gone_tick = len(live_worlds(path))
    os.killpg(up.pid, signal.SIGINT)
    assert swarm.wait(up, timeout=60).returncode == 130
    assert swarm.wait(remote, timeout=60).returncode == 0  # the robots leave by themselves
    leaves = [m.data for m in iter_messages(path, topics="/fault") if m.data["kind"] == "leave"]
    assert sorted(f["robot"] for f in leaves) == [0, 1, 2]
    times = [m.log_time_ns for m in iter_messages(path, topics="/world")]
    assert max(b - a for a, b in zip(times[cut_tick:], times[cut_tick + 1 :], strict=False)) < 0.5e9
    assert gone_tick - cut_tick < 30 * 1000 / 20  # within 30 s of ticks at 20 ms
    assert not swarm.leftovers()
