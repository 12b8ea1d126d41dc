"""A plain run attacked from a plain Zenoh client on its endpoint, as a stranger on the lab's
network could: every attack is refused, counted and logged, and the run goes on to clear with
the very trajectory of the simulator."""

from __future__ import annotations

import collections
import json
import math
import time

import msgpack
import pytest
import zenoh

from swarm.environment.bus import session as bus
from swarm.environment.model.world import WorldParams
from swarm.environment.wire import protocol as wire
from swarm.orchestrator.analysis.logread import iter_messages
from swarm.orchestrator.analysis.traces import trace_differences
from swarm.orchestrator.config import RunConfig

pytestmark = pytest.mark.slow
RUN = "hostile"
LOADS = (2500, 2500, 2500, 2500)
BLOCK = zenoh.CongestionControl.BLOCK


def _pack(**body) -> bytes:
    return msgpack.packb({"v": wire.VERSION, **body}, use_bin_type=True)


def test_every_attack_on_a_plain_run_is_refused_counted_and_logged(swarm, tmp_path):
    port = bus.free_tcp_port()
    logs = tmp_path / "logs"
    up = swarm.start(
        *("up", "--robots", "5", "--spawn", "4", "--lockstep", "--quiet", "--json"),
        *("--loads", ",".join(map(str, LOADS)), "--listen", f"127.0.0.1:{port}"),
        *("--run-id", RUN, "--log-dir", str(logs)),
    )
    endpoint = f"tcp/127.0.0.1:{port}"
    s = bus.open_session(bus.make_config("client", connect=[endpoint]), timeout_s=30)
    status: dict = {}
    refusals: list[wire.Refuse] = []
    subs = [
        s.declare_subscriber(
            wire.topic_key(RUN, "status"), lambda x: status.update(json.loads(x.payload.to_bytes()))
        ),
        s.declare_subscriber(
            f"swarm/{RUN}/to/*/refuse",
            lambda x: refusals.append(wire.Refuse.decode(x.payload.to_bytes())),
        ),
    ]

    def wait(predicate, what, timeout_s=60):
        deadline = time.monotonic() + timeout_s
        while not predicate():
            assert time.monotonic() < deadline and up.poll() is None, f"never saw {what}"
            time.sleep(0.05)

    def hello(robot, nonce=1, host="ghost"):
        return _pack(
            robot=robot, pid=1, host=host, version=wire.software_version(), nonce=nonce,
            address="", rejoin=False, restart="keep",
        )  # fmt: skip

    try:
        wait(lambda: status.get("phase") == "waiting" and status.get("alive") == 4, "4 joins")
        # Ghosts: hellos without liveliness tokens, from ids in and out of the run.
        for _ in range(20):
            s.put(wire.robot_key(RUN, 4, "hello"), hello(4), congestion_control=BLOCK)
            s.put(wire.robot_key(RUN, 7, "hello"), hello(7), congestion_control=BLOCK)
            s.put(wire.robot_key(RUN, 2, "hello"), hello(2, nonce=99), congestion_control=BLOCK)
            for robot in (10**10, 2**63 - 1):
                s.put(wire.robot_key(RUN, 4, "hello"), hello(robot), congestion_control=BLOCK)
            # three hellos a round on key 4: at 0.05 s a round (60 a second) a hub quick to
            # read them went over id 4's hello budget (20 a second, 40 at once) and counted
            # one as over_budget instead of out_of_range; 0.15 s keeps inside it
            time.sleep(0.15)
        s.put(wire.robot_key(RUN, 3, "hello"), hello(3, host="h" * 5_000_000))
        time.sleep(0.5)
        assert status["phase"] == "waiting" and status["alive"] == 4  # no ghost got in
        assert {(r.robot, r.nonce) for r in refusals} == {(7, 1), (2, 99)}  # told, by nonce
        real = swarm.start("robot", "--connect", endpoint, "--run-id", RUN, "--ids", "4")
        wait(lambda: status.get("phase") == "running" and status.get("tick", 0) >= 5, "the run")

        tick = status["tick"]
        choice = dict(tick=tick, robot=2, task=0, state=[1.0] * 4, obs_delay_ms=0.0)
        choice |= dict(choice_delay_ms=0.0, nonce=12345)
        attacks = [
            # forged choices for robot 2, from a process that is not robot 2's
            *[
                (wire.robot_key(RUN, 2, "choice"), _pack(**{**choice, "tick": t}))
                for t in range(tick, tick + 40)
            ],
            # reports that once crashed the environment, and one from no member at all
            *[
                (
                    wire.robot_key(RUN, 1, "report"),
                    _pack(
                        tick=tick,
                        robot=1,
                        fault="policy",
                        detail={"error": "x", key: 1},
                        nonce=5,
                    ),
                )
                for key in ("robot", "kind", "tick", "decided_tick")
            ],
            (
                wire.robot_key(RUN, 1, "report"),
                _pack(tick=tick, robot=1, fault="policy", detail={"error": 7}, nonce=5),
            ),
            (
                wire.robot_key(RUN, 3, "report"),
                _pack(tick=tick, robot=3, fault="policy", detail={"error": "x"}, nonce=5),
            ),
            # poisoned states
            (wire.robot_key(RUN, 2, "choice"), _pack(**{**choice, "state": [math.nan] * 4})),
            (wire.robot_key(RUN, 2, "choice"), _pack(**{**choice, "state": [math.inf] * 4})),
            (wire.robot_key(RUN, 2, "choice"), _pack(**{**choice, "state": ["a"] * 4})),
            # too large to read, and far too large to reach the environment at all
            (wire.robot_key(RUN, 1, "report"), b"\x00" * 100_000),
            (
                wire.robot_key(RUN, 1, "report"),
                _pack(
                    tick=tick, robot=1, fault="policy", detail={"error": "x" * 10_000_000}, nonce=5
                ),
            ),
            # orders to robots that do not name them, and an observation from the far future
            (f"swarm/{RUN}/to/*/kill", wire.Kill(99, tick).encode()),
            (f"swarm/{RUN}/to/*/control", wire.Control(99, "stop", "forged").encode()),
            (f"swarm/{RUN}/to/*/control", _pack(command="stop", reason="old format")),
            (
                wire.to_robot_key(RUN, 1, "obs"),
                wire.Obs(10**9, 1, [0.0] * 4, -1, -1, 0, -1).encode(),
            ),
        ]
        for key, payload in attacks:
            s.put(key, payload, congestion_control=BLOCK)
        flood = 30_000
        for i in range(flood):  # BLOCK: what is counted is the door's, not the sender's drops
            key = wire.robot_key(RUN, 1, "choice")
            s.put(key, b"\xc1" + i.to_bytes(4, "big"), congestion_control=BLOCK)
        done = swarm.wait(up, timeout=180)
    finally:
        for sub in subs:
            sub.undeclare()
        s.close()
    assert done.returncode == 0, done.stderr[-3000:]
    assert swarm.wait(real, timeout=30).returncode == 0
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["cleared"] and summary["alive"] == 5
    assert summary["crashes"] == summary["leaves"] == 0 and summary["joins"] == 5
    path = logs / f"{RUN}.mcap"
    assert path.stat().st_size < 5_000_000  # nothing of the megabyte payloads was kept

    faults = [m.data for m in iter_messages(path, topics="/fault")]
    rejected = [f for f in faults if f["kind"] == "rejected"]
    counted = sum(r["detail"]["count"] for r in rejected)
    assert counted == summary["rejected"] >= flood + 40 + 100
    assert len(rejected) < 100  # the flood is a handful of records, not 30,000
    codes = collections.Counter()
    for r in rejected:
        codes.update(r["detail"]["codes"])
    assert codes["not_msgpack"] == flood
    assert codes["not_member"] >= 40 + 1  # the forged choices, and the stranger's report
    assert codes["no_token"] >= 20  # the ghost of robot 4
    assert codes["unknown_id"] >= 20  # robot 7 in a run of 5
    assert codes["id_taken"] >= 20  # a second process claiming robot 2
    assert codes["out_of_range"] >= 40 + 2  # ids 10**10 and 2**63-1; NaN and inf states
    assert codes["unknown_key"] >= 4 and codes["wrong_type"] >= 2 and codes["too_large"] >= 1
    per_robot = summary["per_robot"]
    assert set(per_robot) <= {str(i) for i in range(5)}  # strangers have no row of their own

    cfg = RunConfig(world=WorldParams(loads=LOADS), robots=5)
    assert trace_differences(path, cfg) == []  # not one forged message changed a thing
    analysed = swarm.run("analyze", str(path), "--json")
    assert analysed.returncode == 0 and json.loads(analysed.stdout)["runs"][0]["verified"]
    assert swarm.run("log", "verify", str(path)).returncode == 0
    assert not swarm.leftovers()
