"""A plain run against a stranger on its endpoint who has not read the wire (issue 23): a hello
flood costs the run little, and no stop, kill, reset, observation, wildcard token or forged
welcome makes a robot leave, die or import what the stranger names."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm.environment.bus import session as bus
from swarm.environment.wire import protocol as wire
from swarm.orchestrator.analysis.logread import iter_messages
from swarm.orchestrator.config import RunConfig
from tests.e2e.conftest import environments

pytestmark = pytest.mark.slow
FLOOD = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_flood.py"
HUGE = "1000000000,1000000000"  # loads no run clears: it ends at --max-ticks


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) / 1024 for line in f if line.startswith("VmRSS:"))


def _environment(up: subprocess.Popen) -> int:
    found = environments(up.pid)
    assert found, "no environment process below swarm up"
    return found[0]


class Status:
    def __init__(self, session, run_id: str) -> None:
        self.last: dict = {}
        self.sub = session.declare_subscriber(wire.topic_key(run_id, "status"), self._take)

    def _take(self, sample) -> None:
        self.last = json.loads(sample.payload.to_bytes())

    def wait(self, up, what, predicate, timeout_s: float = 90) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate(self.last):
            assert time.monotonic() < deadline and up.poll() is None, f"never saw {what}"
            time.sleep(0.05)


def test_a_hello_flood_costs_the_run_little(swarm, tmp_path):
    """One client with no credentials puts hellos as fast as it can (up to 100k a second) for
    3 s, claiming members' ids (fresh nonces) and strangers': the run goes on ticking and ends
    at --max-ticks, the environment's memory stays bounded, and the flood is a few records.
    The figures are printed; benchmarks/bench_flood.py measures them at length."""
    port, run = bus.free_tcp_port(), "flooded"
    logs = tmp_path / "logs"
    up = swarm.start(
        *("up", "--robots", "4", "--loads", HUGE, "--tick-ms", "20", "--max-ticks", "300"),
        *("--listen", f"127.0.0.1:{port}", "--run-id", run, "--log-dir", str(logs)),
        *("--quiet", "--json"),
    )
    endpoint = f"tcp/127.0.0.1:{port}"
    s = bus.open_session(bus.make_config("client", connect=[endpoint]), timeout_s=30)
    status = Status(s, run)
    flooder = None
    try:
        status.wait(up, "the run", lambda x: x.get("phase") == "running" and x["tick"] >= 20)
        env = _environment(up)
        rss0, tick0, t0 = _rss_mb(env), status.last["tick"], time.monotonic()
        flooder = subprocess.Popen(
            [sys.executable, str(FLOOD), "--flood", endpoint, run, "--robots", "4"]
            + ["--rate", "100000", "--flood-s", "3"],
            stdout=subprocess.PIPE,
            start_new_session=True,
        )
        peak = rss0
        while flooder.poll() is None and up.poll() is None:
            peak = max(peak, _rss_mb(env))
            time.sleep(0.1)
        flood_ticks = (status.last.get("tick", tick0) - tick0) / (time.monotonic() - t0)
        sent = json.loads(flooder.stdout.read() or b"{}").get("sent")
        done = swarm.wait(up, timeout=180)
    finally:
        if flooder is not None and flooder.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(flooder.pid, signal.SIGKILL)
        if flooder is not None:
            flooder.wait(10)
            flooder.stdout.close()
        status.sub.undeclare()
        s.close()
    print(f"flood: {sent} hellos; {flood_ticks:.1f} ticks/s; env RSS {rss0:.0f} -> {peak:.0f} MB")
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["ticks"] == 300 and summary["alive"] == 4 and summary["joins"] == 4
    assert peak - rss0 < 100  # was +110 MB and staying, for 10 s of it +530 (issue 23)
    rejected = [
        f.data for f in iter_messages(logs / f"{run}.mcap", topics="/fault")
        if f.data["kind"] == "rejected"
    ]  # fmt: skip
    codes: dict[str, int] = {}
    for r in rejected:
        for code, n in r["detail"]["codes"].items():
            codes[code] = codes.get(code, 0) + n
    assert codes.get("over_budget", 0) > 0 and len(rejected) < 200  # aggregated
    assert not swarm.leftovers()


def test_a_strangers_stop_kill_reset_obs_and_wildcard_token_change_nothing(swarm, tmp_path):
    """Robots started by `swarm robot --give-up-s 1`: were the wildcard token's end believed,
    they would leave in a second; were the stranger's messages, they would stop or die."""
    port, run = bus.free_tcp_port(), "strangers"
    up = swarm.start(
        *("up", "--robots", "3", "--spawn", "0", "--loads", HUGE, "--tick-ms", "10"),
        *("--max-ticks", "400", "--listen", f"127.0.0.1:{port}", "--run-id", run),
        *("--log-dir", str(tmp_path / "logs"), "--quiet", "--json"),
    )
    endpoint = f"tcp/127.0.0.1:{port}"
    s = bus.open_session(bus.make_config("client", connect=[endpoint]), timeout_s=30)
    status = Status(s, run)
    try:
        robots = swarm.start(
            "robot", "--connect", endpoint, "--run-id", run, "--ids", "0-2", "--give-up-s", "1"
        )
        status.wait(up, "the run", lambda x: x.get("phase") == "running" and x["tick"] >= 10)
        token = s.liveliness().declare_token(f"swarm/{run}/alive/**")
        for robot in (0, 1, 2, "*"):
            for tag in (0, 12345):
                put = lambda kind, msg: s.put(wire.to_robot_key(run, robot, kind), msg.encode())  # noqa: E731, B023
                rid = 0 if robot == "*" else robot
                put("control", wire.Control(rid, "stop", "a stranger's", tag))
                put("control", wire.Control(rid, "reset", "a stranger's", tag))
                put("control", wire.Control(rid, "abort", "a stranger's", tag))
                put("kill", wire.Kill(rid, status.last["tick"], 0, tag))
                put("kill", wire.Kill(rid, status.last["tick"], 5, tag))
                put("obs", wire.Obs(status.last["tick"] + 1, rid, [0.0] * 2, -1, -1, 0, -1, tag))
        token.undeclare()
        done = swarm.wait(up, timeout=180)
        robots_done = swarm.wait(robots, timeout=60)
    finally:
        status.sub.undeclare()
        s.close()
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["ticks"] == 400 and summary["alive"] == 3
    assert summary["leaves"] == summary["crashes"] == summary["restarts"] == 0
    assert robots_done.returncode == 0, robots_done.stderr[-3000:]
    assert "without its environment's tag" in robots_done.stderr
    assert not swarm.leftovers()


def test_a_forged_welcome_naming_a_module_is_refused_unimported(swarm, tmp_path):
    """The stranger plays the environment of a run and answers a robot's hello (its nonce is
    on the wire) with a welcome whose policy is a module of its choosing, importable there."""
    (tmp_path / "planted_mod.py").write_text(
        f"open({str(tmp_path / 'imported')!r}, 'w').close()\nPOLICY = None\n"
    )
    port, run = bus.free_tcp_port(), "forged"
    endpoint = f"tcp/127.0.0.1:{port}"
    s = bus.open_session(bus.make_config("router", listen=[endpoint]))
    token = s.liveliness().declare_token(wire.alive_key(run, "env"))
    inbox = bus.declare_fifo_subscriber(s, f"swarm/{run}/robot/**")
    try:
        robot = swarm.start(
            "robot", "--connect", endpoint, "--run-id", run, "--ids", "0",
            env={"PYTHONPATH": str(tmp_path)},
        )  # fmt: skip
        hello = None
        deadline = time.monotonic() + 60
        while hello is None:
            assert time.monotonic() < deadline and robot.poll() is None, "no hello"
            for sample in bus.drain(inbox, 0.2):
                if str(sample.key_expr).endswith("/hello"):
                    hello = wire.Hello.decode(sample.payload.to_bytes())
        config = RunConfig().to_dict() | {"policy": {"name": "planted_mod:POLICY", "params": {}}}
        s.put(
            wire.to_robot_key(run, 0, "welcome"),
            wire.Welcome(0, -1, hello.nonce, config, 1).encode(),
        )
        done = swarm.wait(robot, timeout=60)
    finally:
        inbox.undeclare()
        token.undeclare()
        s.close()
    assert done.returncode == 6, done.stderr[-3000:]
    said = [line for line in done.stderr.splitlines() if "planted_mod" in line]
    assert len(said) == 1 and "is a path this host did not choose" in said[0], done.stderr
    assert not (tmp_path / "imported").exists()  # was: imported, its code run (issue 23)
    assert not swarm.leftovers()


def test_opening_a_log_never_imports_the_module_it_names(swarm, tmp_path):
    """A log is a file anyone may hand over: its config naming ``package.module:Name``
    makes ``swarm analyze``, ``log verify`` and ``log diff`` import nothing (a registered
    name or an entry point still loads)."""
    marker = tmp_path / "imported"
    (tmp_path / "planted_mod.py").write_text(
        f"open({str(marker)!r}, 'w').close()\n"
        "import dataclasses\nfrom swarm.robot.threshold import THRESHOLD\n"
        "POLICY = dataclasses.replace(THRESHOLD, name='planted')\n"
    )
    env = {"PYTHONPATH": str(tmp_path)}
    log = tmp_path / "planted.mcap"
    made = swarm.run(
        *("sim", "--algorithm", "planted_mod:POLICY", "--runs", "1", "--robots", "3"),
        *("--loads", "10,20", "--out", str(log)),
        env=env,
    )
    assert made.returncode == 0 and marker.exists(), made.stderr  # its author's own choice
    marker.unlink()
    for command in (("analyze", str(log), "--json"), ("log", "verify", str(log)),
                    ("log", "diff", str(log), str(log))):  # fmt: skip
        done = swarm.run(*command, env=env)
        assert done.returncode == 0, (command, done.stderr[-2000:])
        assert not marker.exists(), command  # was: imported by analyze (issue 23)
    analysed = json.loads(swarm.run("analyze", str(log), "--json", env=env).stdout)
    assert analysed["runs"][0]["algorithm"] == "planted" and not marker.exists()
