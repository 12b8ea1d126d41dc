"""A secure run (`swarm pki init`, `swarm up --pki`): mutual TLS and the run's access control.

Strangers cannot connect at all; a client holding one robot's certificate can act only as
that robot; and the environment's counters show that nothing else ever reached it."""

from __future__ import annotations

import json
import time

import pytest
import zenoh

from swarm.environment.bus import session as bus
from swarm.environment.model.world import WorldParams
from swarm.environment.security import pki
from swarm.environment.wire import protocol as wire
from swarm.orchestrator.analysis.traces import trace_differences
from swarm.orchestrator.config import RunConfig

pytestmark = pytest.mark.slow
RUN = "secure"
LOADS = (1500, 1500, 1500, 1500)


def _client(endpoint: str, tls=None, ca: str | None = None, timeout_s: float = 10.0):
    config = bus.make_config("client", connect=[endpoint], tls=tls)
    if tls is None and ca is not None:  # TLS, but no certificate of its own to show
        config.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(ca))
    return bus.open_session(config, timeout_s=timeout_s)


def test_pki_init_writes_an_authority_and_private_keys(swarm, tmp_path):
    done = swarm.run("pki", "init", str(tmp_path / "pk"), "--robots", "3", "--host", "10.1.2.3")
    assert done.returncode == 0, done.stderr
    names = ["ca", "env", "watcher", "robot-0", "robot-1", "robot-2"]
    for name in names:
        assert (tmp_path / "pk" / f"{name}.pem").is_file()
        assert (tmp_path / "pk" / f"{name}-key.pem").stat().st_mode & 0o777 == 0o600
    from cryptography import x509

    env = x509.load_pem_x509_certificate((tmp_path / "pk" / "env.pem").read_bytes())
    sans = env.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert "10.1.2.3" in {str(ip) for ip in sans.get_values_for_type(x509.IPAddress)}
    again = swarm.run("pki", "init", str(tmp_path / "pk"), "--robots", "3")
    assert again.returncode == 2 and "--force" in again.stderr  # never overwritten by mistake
    missing = swarm.run("up", "--robots", "4", "--pki", str(tmp_path / "pk"))
    assert missing.returncode == 2 and "robot-3" in missing.stderr and "pki init" in missing.stderr


def test_a_secure_run_admits_only_its_robots_each_as_itself(swarm, tmp_path):
    assert swarm.run("pki", "init", str(tmp_path / "pk"), "--robots", "5").returncode == 0
    assert swarm.run("pki", "init", str(tmp_path / "other"), "--robots", "5").returncode == 0
    port = bus.free_tcp_port()
    endpoint = f"tls/127.0.0.1:{port}"
    logs = tmp_path / "logs"
    up = swarm.start(  # robot 4 joins later, from `swarm robot`: meanwhile the hub waits
        *("up", "--robots", "5", "--spawn", "4", "--lockstep", "--quiet", "--json"),
        *("--pki", str(tmp_path / "pk"), "--loads", ",".join(map(str, LOADS))),
        *("--listen", f"127.0.0.1:{port}", "--run-id", RUN, "--log-dir", str(logs)),
    )
    ca = str(tmp_path / "pk" / "ca.pem")
    # a client holding robot 3's certificate, and one holding the watcher's
    r3 = _client(endpoint, tls=pki.files(tmp_path / "pk", "robot-3"), timeout_s=30)
    watcher = _client(endpoint, tls=pki.files(tmp_path / "pk", "watcher"))
    # who sends forgeries, on sessions of their own (a session hears its own puts locally)
    talkers = [_client(endpoint, tls=pki.files(tmp_path / "pk", n)) for n in ("robot-3", "watcher")]
    # strangers: no certificate, or one from another authority, cannot connect at all
    with pytest.raises(bus.BusError):
        _client(endpoint, ca=ca, timeout_s=2)
    with pytest.raises(bus.BusError):
        _client(endpoint, tls=pki.files(tmp_path / "other", "robot-2"), timeout_s=2)
    got: dict[str, list[str]] = {"own obs": [], "others": [], "status": [], "seed": []}

    def into(name):
        return lambda sample: got[name].append(str(sample.key_expr))

    subs = [
        r3.declare_subscriber(f"swarm/{RUN}/to/3/obs", into("own obs")),
        r3.declare_subscriber(f"swarm/{RUN}/to/2/**", into("others")),
        r3.declare_subscriber(f"swarm/{RUN}/to/4/**", into("others")),
        r3.declare_subscriber(f"swarm/{RUN}/robot/**", into("others")),
        r3.declare_subscriber(f"swarm/{RUN}/world", into("others")),
        watcher.declare_subscriber(f"swarm/{RUN}/status", into("status")),
        watcher.declare_subscriber(f"swarm/{RUN}/to/*/welcome", into("seed")),
        watcher.declare_subscriber(f"swarm/{RUN}/robot/**", into("others")),
    ]
    tokens = [
        talkers[0].liveliness().declare_token(wire.alive_key(RUN, 4)),  # join as robot 4...
        talkers[0].liveliness().declare_token(wire.alive_key(RUN, 2)),
    ]
    block = zenoh.CongestionControl.BLOCK
    choice = wire.Choice(0, 2, 0, [1.0] * 4, 0.0, 0.0, 1).encode()
    forged = [
        (wire.robot_key(RUN, 2, "choice"), choice),  # speak for robot 2
        (wire.robot_key(RUN, 4, "hello"), wire.Hello(4, 1, "x", "0", 1).encode()),  # ...say hello
        (wire.to_robot_key(RUN, 2, "kill"), wire.Kill(2, 0).encode()),  # kill robot 2
        (wire.to_robot_key(RUN, 1, "control"), wire.Control(1, "stop", "x").encode()),
        (wire.topic_key(RUN, "status"), b"{}"),
    ]

    def attack() -> None:
        for _ in range(5):
            for key, payload in forged:
                for talker in talkers:
                    talker.put(key, payload, congestion_control=block)
            time.sleep(0.05)

    def wait(predicate, what) -> None:
        deadline = time.monotonic() + 60
        while not predicate():
            assert time.monotonic() < deadline and up.poll() is None, f"never saw {what}"
            time.sleep(0.05)

    watching = swarm.start(
        *("watch", "--connect", endpoint, "--run-id", RUN, "--json"),
        *("--pki", str(tmp_path / "pk"), "--wait-s", "60"),
    )
    try:
        wait(lambda: got["status"], "the hub waiting for robot 4")
        doctor = swarm.run("doctor", "--connect", endpoint, "--run-id", RUN, "--pki", str(tmp_path / "pk"))  # fmt: skip
        assert doctor.returncode == 0, doctor.stdout + doctor.stderr
        assert (
            f"run '{RUN}': swarm {wire.software_version()}, wire v{wire.VERSION}" in doctor.stdout
        )
        attack()  # while the hub waits: robot 4's place is free
        time.sleep(0.5)
        late = swarm.start(
            *("robot", "--connect", endpoint, "--run-id", RUN, "--ids", "4"),
            *("--pki", str(tmp_path / "pk")),
        )
        wait(lambda: got["own obs"], "the run start")
        attack()  # while it runs
        done = swarm.wait(up, timeout=180)
    finally:
        for entity in subs + tokens:
            entity.undeclare()
        for session in (r3, watcher, *talkers):
            session.close()
    assert swarm.wait(late, timeout=30).returncode == 0
    watched = swarm.wait(watching, timeout=60)  # `swarm watch --pki`: the watcher's certificate
    assert watched.returncode == 0, watched.stderr[-2000:]
    assert json.loads(watched.stdout.strip().splitlines()[-1])["phase"] == "done"
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["cleared"] and summary["alive"] == 5 and summary["joins"] == 5
    assert summary["per_robot"]["4"]["joins"] == 1  # the real robot 4, not robot 3's forgery
    assert summary["rejected"] == summary["crashes"] == summary["leaves"] == 0  # none got in
    assert got["own obs"] and got["status"]  # each credential works for what it allows...
    assert got["others"] == [] and got["seed"] == []  # ...and for nothing else
    path = logs / f"{RUN}.mcap"
    assert trace_differences(path, RunConfig(world=WorldParams(loads=LOADS), robots=5)) == []
    verified = swarm.run("log", "verify", str(path), "--pki", str(tmp_path / "pk"))
    assert verified.returncode == 0 and "signed by the run's environment" in verified.stdout
    foreign = swarm.run("log", "verify", str(path), "--pki", str(tmp_path / "other"))
    assert foreign.returncode == 1 and "not issued by" in foreign.stdout
    # compare, as analyze, reads only logs the authority signed when given --pki
    compared = swarm.run("compare", str(path), str(path), "--pki", str(tmp_path / "pk"), "--json")
    assert compared.returncode == 0, compared.stderr
    assert json.loads(compared.stdout)["pki"] == str(tmp_path / "pk" / "ca.pem")
    refused = swarm.run("compare", str(path), str(path), "--pki", str(tmp_path / "other"))
    assert refused.returncode == 1 and "--pki: only logs its authority signed" in refused.stderr
    assert not swarm.leftovers()
