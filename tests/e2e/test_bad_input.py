"""Bad input: a wrong CLI value gets one line and exit 2; a malformed message on the bus is
dropped, counted and logged while the run goes on."""

from __future__ import annotations

import collections
import json
import time

import msgpack
import pytest
import zenoh

from environment import bus
from environment import protocol as wire
from orchestrator.analysis.logread import iter_messages


@pytest.mark.parametrize(
    "args,needle",
    [
        (["sim", "--robots", "0"], "--robots"),
        (["sim", "--loads", "100,abc"], "--loads"),
        (["sim", "--loads", "100,-5"], "--loads"),
        (["sim", "--noise", "-0.1"], "--noise"),
        (["sim", "--algorithm", "greedy"], "--algorithm"),
        (["sim", "--arrivals", "1,2,3"], "--arrivals"),
        (["sim", "--theta-min", "50", "--theta-max", "10"], "--theta-min"),
        (["sim", "--learning-rate", "1.5"], "--learning-rate"),
        (["sim", "--out", "x.mcap", "--runs", "3"], "--out"),
        (["up", "--loss", "1.5"], "--loss"),
        (["up", "--crash", "3at5"], "--crash"),
        (["up", "--delay-ms", "fast"], "--delay-ms"),
        (["up", "--algorithm", "oracle"], "--algorithm"),
        (["up", "--run-id", "a/b"], "--run-id"),
        (["up", "--listen", "nohost"], "--listen"),
        (["robot", "--connect", "tcp/127.0.0.1:7447", "--run-id", "x", "--ids", "9-3"], "ids"),
        (["sim", "--algorithm", "no_such_mod:POLICY"], "install the package that provides it"),
        (["sim", "--algorithm", "robot.threshold:response"], "not a robot.policy.Policy"),
        (["sim", "--algorithm", "lrp", "--param", "learning_rate=2"], "--learning-rate must be"),
        (
            ["sim", "--algorithm", "ant", "--param", "leave=often"],
            "--param leave must be a number: 'often'",
        ),
        (["sim", "--algorithm", "ant", "--param", "leave=1.5"], "--param leave must be"),
        (["sim", "--param", "sigmaa=1"], "has no parameter 'sigmaa'"),
        (["sim", "--param", "sigma"], "NAME=VALUE"),
        (["sim", "--algorithm", "ant", "--selection", "max"], "no parameter --selection"),
        (["sim", "--selection", "best"], "--selection must be one of max, random"),
        (["sim", "--param-file", "missing.toml"], "--param-file"),
        (["policy", "show", "greedy"], "unknown policy 'greedy'"),
        (["policy", "check", "lrep", "--param", "epsilon=0"], "--param epsilon must be"),
        (["experiment", "paper", "--out", "x", "--algorithms", "rtm"], "--algorithms"),
    ],
)
def test_a_bad_cli_value_is_one_line_exit_2(swarm, args, needle):
    done = swarm.run(*args, timeout=60)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert needle in lines[0] and lines[0].startswith("swarm: error:")


@pytest.mark.slow
def test_malformed_messages_on_the_bus_are_rejected_and_logged(swarm, tmp_path):
    port = bus.free_tcp_port()
    proc = swarm.start(
        "up",
        "--robots",
        "3",
        "--quiet",
        "--json",
        "--tick-ms",
        "20",
        "--max-ticks",
        "250",
        "--arrivals",
        "2",
        "--arrival-decay",
        "0",
        "--listen",
        f"127.0.0.1:{port}",
        "--run-id",
        "bad",
        "--log-dir",
        str(tmp_path / "logs"),
    )
    session = bus.open_session(
        bus.make_config("client", connect=[f"tcp/127.0.0.1:{port}"]), timeout_s=30
    )
    try:
        status = {}
        sub = session.declare_subscriber(
            wire.topic_key("bad", "status"),
            lambda s: status.update(json.loads(s.payload.to_bytes())),
        )
        deadline = time.monotonic() + 60
        while status.get("phase") != "running" or status.get("tick", 0) < 5:
            assert time.monotonic() < deadline, "the run did not start"
            time.sleep(0.05)
        tick = status["tick"]
        key = wire.robot_key("bad", 1, "choice")
        good = dict(
            v=wire.VERSION,
            tick=tick,
            robot=1,
            task=0,
            state=[1.0] * 4,
            obs_delay_ms=0.0,
            choice_delay_ms=0.0,
        )
        bad = [
            b"\xc1\x00garbage",  # not msgpack
            msgpack.packb([1, 2, 3]),  # not a map
            msgpack.packb({**good, "task": "zero"}),  # wrong type
            msgpack.packb({**good, "task": 17}),  # unknown task index
            msgpack.packb({**good, "tick": 0}),  # a tick long gone
            msgpack.packb({**good, "robot": 2}),  # id does not match its key
            msgpack.packb({**good, "v": 99}),  # unknown schema version
        ]
        for payload in bad:
            session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        session.put(wire.robot_key("bad", "x", "choice"), b"\x00")  # not a robot key
        done = swarm.wait(proc, timeout=90)
        sub.undeclare()
    finally:
        session.close()
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["ticks"] == 250 and summary["alive"] == 3  # the run went on to the end
    rejected = [
        m.data
        for m in iter_messages(tmp_path / "logs" / "bad.mcap", topics="/fault")
        if m.data["kind"] == "rejected"
    ]
    reasons = " | ".join(r["detail"]["reason"] for r in rejected)
    assert summary["rejected"] == len(rejected) >= 8, reasons
    for needle in (
        "not msgpack",
        "expected a map",
        "wrong type",
        "unknown task index",
        "long gone",
        "does not match its key",
        "schema version",
        "not a robot key",
    ):
        assert needle in reasons
    per_kind = collections.Counter(m.topic for m in iter_messages(tmp_path / "logs" / "bad.mcap"))
    assert per_kind["/world"] == 250
    assert not swarm.leftovers()
