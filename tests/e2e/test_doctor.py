"""`swarm doctor` on one machine: the failures it names that need no second host (a port in
use, a wrong run id, another swarm version), each with what to do."""

from __future__ import annotations

import time

import pytest

from swarm.environment.bus import session as bus
from swarm.environment.wire import protocol as wire

pytestmark = pytest.mark.slow


def test_doctor_names_a_port_in_use_a_wrong_run_id_and_another_version(swarm, tmp_path):
    port = bus.free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    up = swarm.start(
        "up", "--robots", "2", "--loads", "100000", "--tick-ms", "50", "--quiet",
        "--listen", f"127.0.0.1:{port}", "--run-id", "doc", "--log-dir", str(tmp_path / "logs"),
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while "run 'doc' is here" not in (seen := swarm.run("doctor", "--connect", endpoint, "--run-id", "doc")).stdout:  # fmt: skip
        assert up.poll() is None and time.monotonic() < deadline, seen.stdout + seen.stderr
        time.sleep(0.5)
    assert seen.returncode == 0, seen.stdout
    in_use = swarm.run("doctor", "--listen", f"127.0.0.1:{port}")
    assert in_use.returncode != 0 and f"port {port} on 127.0.0.1 is in use" in in_use.stdout
    wrong = swarm.run("doctor", "--connect", endpoint, "--run-id", "dco")
    assert wrong.returncode != 0
    assert "no environment for run 'dco' here; the runs there: doc: check --run-id" in wrong.stdout
    # another swarm's environment on the same router, announcing another version
    session = bus.open_session(bus.make_config("client", connect=[endpoint]))
    try:
        tokens = [
            session.liveliness().declare_token(wire.alive_key("old", "env")),
            session.liveliness().declare_token(f"{wire.PREFIX}/old/version/v{wire.VERSION}/0.0.1"),
        ]
        other = swarm.run("doctor", "--connect", endpoint)
        assert other.returncode != 0, other.stdout
        assert "version mismatch with run 'old': it runs swarm 0.0.1" in other.stdout
        assert "install the same swarm version on every machine" in other.stdout
        for token in tokens:
            token.undeclare()
    finally:
        session.close()
    up.send_signal(2)
    assert swarm.wait(up, 60).returncode == 130
    assert not swarm.leftovers()
