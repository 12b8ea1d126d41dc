"""What `swarm doctor` finds out about an endpoint: a list of findings in plain words.

Step by step, each building on the last: can the endpoint's address be reached
over TCP at all (and how fast), can a Zenoh session be opened through it, how
long a round trip to its router takes, which runs it serves (their
environments' tokens), which swarm and wire version each environment speaks,
how many robots each has, and, given a run id, whether that run is there. Only
reads: it declares nothing a run could mistake for a robot, and sends traffic
only to the endpoint it was given.
"""

from __future__ import annotations

import errno
import json
import socket
import statistics
import time
from dataclasses import dataclass, field

from swarm.environment.bus import session as bus
from swarm.environment.wire import protocol as wire

TCP_TIMEOUT_S = 3.0
ROUND_TRIPS = 5
STATUS_WAIT_S = 1.0


@dataclass
class Finding:
    ok: bool
    text: str


@dataclass
class Report:
    findings: list[Finding] = field(default_factory=list)

    def add(self, ok: bool, text: str) -> bool:
        self.findings.append(Finding(ok, text))
        return ok

    @property
    def ok(self) -> bool:
        return all(f.ok for f in self.findings)


def check_listen(report: Report, listen: str) -> None:
    """Whether this machine could listen on ``HOST:PORT`` (the environment's --listen)."""
    host, _, port = listen.rpartition(":")
    host = host.strip("[]")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        try:
            probe.bind((host, int(port)))
        except OSError as err:
            if err.errno == errno.EADDRINUSE:
                report.add(False, f"port {port} on {host} is in use by another process (another environment or router?): pick another --listen port, or stop it")  # fmt: skip
            elif err.errno == errno.EADDRNOTAVAIL:
                report.add(False, f"{host} is not an address of this machine: --listen takes one of its own addresses (see 'ip addr')")  # fmt: skip
            else:
                report.add(False, f"cannot listen on {listen}: {err.strerror}")
            return
    report.add(True, f"{listen} is free to listen on")


def check_tcp(report: Report, host: str, port: int) -> bool:
    started = time.perf_counter()
    try:
        with socket.create_connection((host, port), timeout=TCP_TIMEOUT_S):
            rtt_ms = (time.perf_counter() - started) * 1000
    except socket.gaierror:
        return report.add(False, f"cannot resolve the host name {host!r}: check the address in --connect")  # fmt: skip
    except TimeoutError:
        return report.add(False, f"no answer from {host}:{port} within {TCP_TIMEOUT_S:g} s: a firewall drops the traffic, or the host is down or the address wrong")  # fmt: skip
    except ConnectionRefusedError:
        return report.add(False, f"{host} answers but nothing listens on port {port}: start the environment ('swarm up --listen {host}:{port}') or check the port")  # fmt: skip
    except OSError as err:
        if err.errno in (errno.EHOSTUNREACH, errno.ENETUNREACH):
            return report.add(False, f"no route to {host}: wrong address, or this machine is on another network")  # fmt: skip
        return report.add(False, f"cannot reach {host}:{port}: {err.strerror}")
    return report.add(True, f"{host}:{port} accepts TCP connections (connect took {rtt_ms:.1f} ms)")


def probe(
    connect: str | None, run_id: str | None = None, listen: str | None = None, tls=None
) -> Report:
    """Every check, in order; ``tls``: the watcher's certificate, to probe a secure run."""
    report = Report()
    if listen is not None:
        check_listen(report, listen)
    if connect is None:
        return report
    proto, _, host_port = connect.partition("/")
    host, _, port = host_port.rpartition(":")
    if proto in ("tcp", "tls") and not check_tcp(report, host.strip("[]"), int(port)):
        return report
    try:
        config = bus.make_config("client", connect=[connect], tls=tls)
        session = bus.open_session(config, timeout_s=5.0)
    except bus.BusError as err:
        report.add(False, f"no Zenoh router answers at {connect}: {err}")
        return report
    try:
        _check_runs(report, session, connect, run_id)
    finally:
        session.close()
    return report


def _tokens(session, key: str, timeout_s: float = 2.0) -> list[str]:
    return [
        str(reply.ok.key_expr)
        for reply in session.liveliness().get(key, timeout=timeout_s)
        if reply.ok is not None
    ]


def _check_runs(report: Report, session, connect: str, run_id: str | None) -> None:
    times = []
    for _ in range(ROUND_TRIPS):
        started = time.perf_counter()
        envs = _tokens(session, f"{wire.PREFIX}/*/alive/env")
        times.append((time.perf_counter() - started) * 1000)
    report.add(True, f"Zenoh session open; round trip to the router {statistics.median(times):.1f} ms (median of {ROUND_TRIPS})")  # fmt: skip
    runs = {r for r in map(wire.run_of_env_key, envs) if r is not None}
    if run_id is not None and run_id not in runs:  # a secure run answers only named queries
        envs = _tokens(session, wire.alive_key(run_id, "env"))
        runs |= {r for r in map(wire.run_of_env_key, envs) if r is not None}
    runs = sorted(runs)
    if not runs:
        report.add(run_id is None, f"no run's environment is visible at {connect} (a router with no environment behind it yet?)")  # fmt: skip
    ours = wire.software_version()
    for run in runs:
        _check_run(report, session, run, ours)
    if run_id is not None and runs and run_id not in runs:
        report.add(False, f"no environment for run '{run_id}' here; the runs there: {', '.join(runs)}: check --run-id")  # fmt: skip
    elif run_id is not None and run_id in runs:
        report.add(True, f"run '{run_id}' is here")


def _check_run(report: Report, session, run: str, ours: str) -> None:
    versions = [v for v in map(wire.parse_version_key, _tokens(session, f"{wire.PREFIX}/{run}/version/**")) if v]  # fmt: skip
    robots = sorted(r for r in map(_robot_of, _tokens(session, f"{wire.PREFIX}/{run}/alive/*")) if r is not None)  # fmt: skip
    status = _status(session, run)
    seen = f"{len(robots)} robot tokens" + (f" (ids {_ranges(robots)})" if robots else "")
    phase = f", {status['phase']}: {status['alive']} of {status['expected']} robots in, tick {status['tick']}" if status else ""  # fmt: skip
    if not versions:
        report.add(True, f"run '{run}': {seen}{phase}; its version is not announced (an older swarm)")  # fmt: skip
        return
    _, their_wire, theirs = versions[0]
    same = their_wire == wire.VERSION and theirs == ours
    report.add(True, f"run '{run}': swarm {theirs}, wire v{their_wire}; {seen}{phase}")
    if not same:
        report.add(False, f"version mismatch with run '{run}': it runs swarm {theirs} (wire v{their_wire}), this machine swarm {ours} (wire v{wire.VERSION}): install the same swarm version on every machine")  # fmt: skip


def _robot_of(key: str) -> int | None:
    try:
        robot, kind = wire.parse_robot_key(key)
    except wire.ProtocolError:
        return None
    return robot if kind == "alive" else None


def _status(session, run: str) -> dict | None:
    """The run's latest status (about 8 a second), if one comes within STATUS_WAIT_S."""
    got: list[bytes] = []
    sub = session.declare_subscriber(wire.topic_key(run, "status"), lambda s: got.append(s.payload.to_bytes()))  # fmt: skip
    deadline = time.monotonic() + STATUS_WAIT_S
    while not got and time.monotonic() < deadline:
        time.sleep(0.05)
    sub.undeclare()
    try:
        status = json.loads(got[-1]) if got else None
    except ValueError:
        return None
    keys = ("phase", "alive", "expected", "tick")
    return status if isinstance(status, dict) and all(k in status for k in keys) else None


def _ranges(ids: list[int]) -> str:
    from swarm.environment.model.ids import format_ids

    return format_ids(ids)
