"""swarm.environment.bus.session against real Zenoh on tcp/127.0.0.1:<free port>, multicast off.

The test process is the router (the hub); the robot side is a client in a
subprocess, never a fork. Every subprocess is stopped (SIGINT, wait, SIGKILL)
in the fixture's teardown, whatever the test did.
"""

from __future__ import annotations

import functools
import os
import queue
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest
import zenoh

from swarm.environment.bus import session as bus

ROOT = Path(__file__).resolve().parents[2]
MESSAGES = 1000
WAIT_S = 10.0

# The client: echoes every message on <prefix>/to_child to <prefix>/from_child, and
# holds a liveliness token on <prefix>/child/alive. argv: root endpoint prefix wait.
CHILD = r"""
import ctypes, signal, sys
sys.path.insert(0, sys.argv[1])
from swarm.environment.bus import session as bus

ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG: never outlive the test
endpoint, prefix, wait = sys.argv[2], sys.argv[3], sys.argv[4]
session = bus.open_session(bus.make_config("client", connect=[endpoint]))
inbox = bus.declare_fifo_subscriber(session, prefix + "/to_child")
outbox = bus.declare_reliable_publisher(session, prefix + "/from_child")
token = session.liveliness().declare_token(prefix + "/child/alive")
timeout_s = None if wait == "blocking" else 1.0
try:
    while True:
        for sample in bus.drain(inbox, timeout_s):
            payload = sample.payload.to_bytes()
            if payload == b"stop":
                sys.exit(0)
            outbox.put(payload)
except KeyboardInterrupt:
    sys.exit(130)
finally:
    session.close()
"""


@pytest.fixture
def hub():
    """A router session on a free loopback port: (session, endpoint)."""
    address = bus.endpoint("127.0.0.1", bus.free_tcp_port())
    session = bus.open_session(bus.make_config("router", listen=[address]))
    try:
        yield session, address
    finally:
        session.close()


@pytest.fixture
def spawn():
    """Start CHILD clients; all are stopped at teardown even if the test failed."""
    children: list[subprocess.Popen] = []

    def start(address: str, prefix: str, wait: str = "timed") -> subprocess.Popen:
        command = [sys.executable, "-c", CHILD, str(ROOT), address, prefix, wait]
        children.append(subprocess.Popen(command))
        return children[-1]

    try:
        yield start
    finally:
        for child in children:
            if child.poll() is None:
                child.send_signal(signal.SIGINT)
        for child in children:
            try:
                child.wait(timeout=5)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()


def _prefix() -> str:
    return f"test/bus/{uuid.uuid4().hex[:8]}"


def _wait_for_join(alive: bus.FifoSubscriber, child: subprocess.Popen) -> zenoh.Sample:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        assert child.poll() is None, f"child exited with {child.returncode} before joining"
        for sample in bus.drain(alive, 0.1):
            if sample.kind == zenoh.SampleKind.PUT:
                return sample
    pytest.fail(f"no liveliness token from the child within {WAIT_S} s")


def _wait_until_routed(publisher: zenoh.Publisher) -> None:
    deadline = time.monotonic() + WAIT_S
    while not publisher.matching_status:
        assert time.monotonic() < deadline, "the child's subscriber never reached the router"
        time.sleep(0.01)


@pytest.mark.parametrize("child_wait", ["timed", "blocking"])
def test_messages_both_ways_none_lost_in_order(hub, spawn, child_wait):
    session, address = hub
    prefix = _prefix()
    alive = bus.declare_liveliness_subscriber(session, prefix + "/child/alive")
    echoes = bus.declare_fifo_subscriber(session, prefix + "/from_child")
    outbox = bus.declare_reliable_publisher(session, prefix + "/to_child")
    child = spawn(address, prefix, child_wait)
    _wait_for_join(alive, child)
    _wait_until_routed(outbox)

    padding = b"x" * 1000
    for seq in range(MESSAGES):  # a burst, no waiting: BLOCK must hold, not drop
        outbox.put(b"%06d:" % seq + padding)
    received: list[int] = []
    while len(received) < MESSAGES:
        samples = bus.drain(echoes, WAIT_S)
        assert samples, f"only {len(received)}/{MESSAGES} echoes after {WAIT_S} s of silence"
        received += [int(sample.payload.to_bytes()[:6]) for sample in samples]
    assert received == list(range(MESSAGES))
    assert bus.drain(echoes, 0.2) == []

    outbox.put(b"stop")
    assert child.wait(timeout=WAIT_S) == 0


def test_liveliness_token_seen_then_seen_gone_after_sigkill(hub, spawn):
    session, address = hub
    prefix = _prefix()
    joins = bus.declare_liveliness_subscriber(session, prefix + "/child/alive")
    child = spawn(address, prefix)
    _wait_for_join(joins, child)

    # Declared after the token exists: history=True must report it at once.
    watcher = bus.declare_liveliness_subscriber(session, prefix + "/**", history=True)
    (present,) = bus.drain(watcher, WAIT_S)
    assert present.kind == zenoh.SampleKind.PUT
    assert str(present.key_expr) == prefix + "/child/alive"

    killed = time.perf_counter()
    child.kill()
    gone = bus.drain(watcher, WAIT_S)
    seen_gone_s = time.perf_counter() - killed
    assert [sample.kind for sample in gone] == [zenoh.SampleKind.DELETE]
    assert str(gone[0].key_expr) == prefix + "/child/alive"
    print(f"\nliveliness: SIGKILLed client seen gone after {1e3 * seen_gone_s:.1f} ms")


def test_the_environments_token_news_is_bounded_whatever_a_client_declares(hub):
    """A client declares and undeclares robot tokens far faster than anyone takes the news:
    one robot's flapping folds to its last words; 200 robots' tokens past room are counted
    as dropped, not queued; the environment's own token and strangers' keys are passed over."""
    from swarm.environment.bus.liveliness import Tokens
    from swarm.environment.wire import protocol as wire

    session, address = hub
    run = "r" + uuid.uuid4().hex[:8]
    woken = threading.Event()
    tokens = Tokens(session, run, woken.set, most=16)
    client = bus.open_session(bus.make_config("client", connect=[address]))
    try:
        liveliness = client.liveliness()
        for _ in range(100):
            liveliness.declare_token(wire.alive_key(run, 3)).undeclare()
        held = [liveliness.declare_token(wire.alive_key(run, 3))]
        held.append(liveliness.declare_token(wire.alive_key(run, "env")))
        held.append(liveliness.declare_token(f"{wire.PREFIX}/{run}/alive/not-a-robot"))
        deadline = time.monotonic() + WAIT_S
        news, dropped = [], 0
        while (3, True) not in news[-1:] and time.monotonic() < deadline:
            time.sleep(0.2)
            news += tokens.poll()
        assert woken.is_set() and set(news) == {(3, False), (3, True)} and len(news) <= 16
        assert news[-1] == (3, True) and tokens.dropped == 0
        held += [liveliness.declare_token(wire.alive_key(run, r)) for r in range(10, 210)]
        deadline = time.monotonic() + WAIT_S
        while (len(news) < 200 and dropped == 0) and time.monotonic() < deadline:
            time.sleep(0.5)
            news, dropped = tokens.poll(), tokens.dropped
        assert 8 < len(news) <= 16 and dropped > 0 and len(news) + dropped <= 200, (news, dropped)
    finally:
        tokens.undeclare()
        client.close()


def test_client_without_router_raises_bus_error_naming_endpoint():
    address = bus.endpoint("127.0.0.1", bus.free_tcp_port())  # nothing listens there
    started = time.perf_counter()
    with pytest.raises(bus.BusError) as raised:
        bus.open_session(bus.make_config("client", connect=[address]), timeout_s=0.5)
    print(f"\nopen_session gave up after {time.perf_counter() - started:.2f} s")
    assert address in str(raised.value)
    assert "start the environment" in str(raised.value)
    assert "--connect" in str(raised.value)


def test_client_retries_until_router_is_up():
    address = bus.endpoint("127.0.0.1", bus.free_tcp_port())
    opened: list[zenoh.Session] = []
    client = threading.Thread(
        target=lambda: opened.append(
            bus.open_session(bus.make_config("client", connect=[address]), timeout_s=WAIT_S)
        )
    )
    client.start()
    time.sleep(0.3)  # the client's first attempts fail: no router yet
    router = bus.open_session(bus.make_config("router", listen=[address]))
    try:
        client.join(WAIT_S + 1)
        assert opened, "the client never connected once the router was up"
        assert router.info.zid() in opened[0].info.routers_zid()
    finally:
        for session in opened:
            session.close()
        router.close()


def test_router_on_busy_port_raises_bus_error_naming_endpoint(hub):
    _, address = hub
    with pytest.raises(bus.BusError, match=address.replace(".", r"\.")):
        bus.open_session(bus.make_config("router", listen=[address]))


class _SlowHandover:
    """A hand-over queue whose put() lags, to widen any window for overtaking."""

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue[object] = queue.SimpleQueue()

    def put(self, item: object) -> None:
        time.sleep(0.0005)
        self._queue.put(item)

    def get(self, timeout: float | None = None) -> object:
        return self._queue.get(timeout=timeout)


@pytest.mark.parametrize("handover", ["real", "slow"])
def test_drain_keeps_order_across_timeouts_and_handovers(hub, handover):
    # Tiny timeouts leave the helper thread armed between drains: the case where
    # a sample could overtake another if two readers shared the channel.
    session, _ = hub
    key = _prefix() + "/local"
    inbox = bus.declare_fifo_subscriber(session, key)
    if handover == "slow":
        inbox._handoff = _SlowHandover()
    outbox = bus.declare_reliable_publisher(session, key)
    count = 5000

    def publish() -> None:
        for seq in range(count):
            outbox.put(b"%d" % seq)
            if seq % 50 == 0:
                time.sleep(0.001)

    publisher = threading.Thread(target=publish)
    publisher.start()
    received: list[int] = []
    empty_drains = 0
    deadline = time.monotonic() + WAIT_S
    while len(received) < count and time.monotonic() < deadline:
        samples = bus.drain(inbox, 0.0002)
        empty_drains += not samples
        received += [int(sample.payload.to_bytes()) for sample in samples]
    publisher.join()
    assert empty_drains > 0, "no drain timed out: the armed-between-drains case never ran"
    assert received == list(range(count))


@pytest.mark.parametrize("wait", ["blocking", "blocking after a timed wait", "timed"])
@pytest.mark.parametrize("target", ["process", "other thread"])
def test_ctrl_c_interrupts_a_waiting_drain(hub, wait, target):
    # A terminal's Ctrl-C is process-directed; raise_signal from a timer thread lands
    # on that thread, the worst case for a main thread blocked in a wait.
    session, _ = hub
    inbox = bus.declare_fifo_subscriber(session, _prefix() + "/nobody")
    if wait == "blocking after a timed wait":
        assert bus.drain(inbox, 0.01) == []  # leaves the helper thread armed
    if target == "process":
        send = functools.partial(os.kill, os.getpid(), signal.SIGINT)
    else:
        send = functools.partial(signal.raise_signal, signal.SIGINT)
    interrupt = threading.Timer(0.2, send)
    interrupt.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            bus.drain(inbox, 30.0 if wait == "timed" else None)
    finally:
        interrupt.cancel()
        interrupt.join()


def test_dropped_subscriber_ends_its_helper_thread(hub):
    session, _ = hub

    def pumps() -> list[threading.Thread]:
        return [thread for thread in threading.enumerate() if thread.name.startswith("bus-drain")]

    before = pumps()
    inbox = bus.declare_fifo_subscriber(session, _prefix() + "/dropped")
    assert bus.drain(inbox, 0.01) == []  # starts and arms the helper thread
    (pump,) = set(pumps()) - set(before)
    del inbox
    pump.join(WAIT_S)
    assert not pump.is_alive()


def test_drain_times_out_empty_then_fails_once_closed(hub):
    session, _ = hub
    inbox = bus.declare_fifo_subscriber(session, _prefix() + "/nobody")
    assert bus.drain(inbox, 0.05) == []
    assert bus.drain(inbox, 0) == []
    inbox.undeclare()
    with pytest.raises(bus.BusError, match="closed"):
        bus.drain(inbox, 1.0)


@pytest.mark.parametrize("mode", ["rooter", "", "Router", "client "])
def test_make_config_rejects_bad_mode(mode):
    with pytest.raises(ValueError, match="router|client|peer") as raised:
        bus.make_config(mode, listen=["tcp/127.0.0.1:7447"])
    assert repr(mode) in str(raised.value)


@pytest.mark.parametrize(
    "bad",
    [
        "127.0.0.1:7447",
        "tcp/127.0.0.1",
        "tcp//127.0.0.1:7447",
        "tcp/127.0.0.1:99999",
        "http/127.0.0.1:7447",
        "tcp/127.0.0.1:7447 ",
        "tcp/0.0.0.0 :7447",
    ],
)
def test_make_config_rejects_bad_endpoint(bad):
    with pytest.raises(ValueError, match="tcp/127.0.0.1:7447") as raised:
        bus.make_config("client", connect=[bad])
    assert repr(bad) in str(raised.value)
    with pytest.raises(ValueError, match="<proto>/<host>:<port>"):
        bus.make_config("router", listen=[bad])


def test_make_config_needs_the_endpoints_its_mode_uses():
    with pytest.raises(ValueError, match="listen"):
        bus.make_config("router")
    with pytest.raises(ValueError, match="connect"):
        bus.make_config("client")
    with pytest.raises(ValueError, match="port 0"):
        bus.make_config("client", connect=["tcp/127.0.0.1:0"])
    with pytest.raises(ValueError, match="lease_ms"):
        bus.make_config("client", connect=["tcp/127.0.0.1:7447"], lease_ms=0)


def test_make_config_writes_what_it_was_given():
    config = bus.make_config(
        "router", listen=["tcp/127.0.0.1:7447"], lease_ms=2000, timestamping=True
    )
    assert config.get_json("mode") == '"router"'
    assert config.get_json("scouting/multicast/enabled") == "false"
    assert config.get_json("listen/endpoints") == '["tcp/127.0.0.1:7447"]'
    assert config.get_json("connect/endpoints") == "[]"
    assert config.get_json("transport/link/tx/lease") == "2000"
    assert config.get_json("timestamping/enabled") == "true"
    peer = bus.make_config("peer")
    assert peer.get_json("listen/endpoints") == "[]"  # never Zenoh's tcp/[::]:0


def test_endpoint_and_free_port():
    port = bus.free_tcp_port()
    assert 0 < port < 65536
    assert bus.endpoint("127.0.0.1", port) == f"tcp/127.0.0.1:{port}"
    assert bus.endpoint("::1", 7447) == "tcp/[::1]:7447"
    with pytest.raises(ValueError, match="port"):
        bus.endpoint("127.0.0.1", 70000)
    assert bus.check_endpoint("tcp/10.0.0.2:7447", "connect") == "tcp/10.0.0.2:7447"
    with pytest.raises(ValueError, match="bad connect endpoint 'tcp/x'"):
        bus.check_endpoint("tcp/x", "connect")


def _lingering(pid_fds) -> list[bytes]:
    import socket as socketmod
    import stat
    import struct

    found = []
    for fd in pid_fds:
        try:
            if not stat.S_ISSOCK(os.fstat(fd).st_mode):
                continue
            with socketmod.socket(fileno=os.dup(fd)) as s:
                if s.type == socketmod.SOCK_STREAM:
                    found.append(s.getsockopt(socketmod.SOL_SOCKET, socketmod.SO_LINGER, 8))
        except OSError:
            continue
    return [f for f in found if struct.unpack("ii", f)[0]]


def test_unlinger_turns_zenohs_10_s_linger_off_on_every_link(hub, spawn):
    """Zenoh sets SO_LINGER 10 s on each TCP link (a dead link's close() then blocks a
    runtime worker, docs/lan.md); unlinger_sockets turns it off, and the link still works."""
    session, address = hub
    prefix = _prefix()
    alive = bus.declare_liveliness_subscriber(session, f"{prefix}/child/alive")
    child = spawn(address, prefix)
    _wait_for_join(alive, child)
    fds = lambda: [int(fd) for fd in os.listdir("/proc/self/fd")]  # noqa: E731
    assert _lingering(fds()), "Zenoh no longer sets a linger: revisit docs/lan.md"
    assert bus.unlinger_sockets() >= 1
    assert _lingering(fds()) == [] and bus.unlinger_sockets() == 0
    inbox = bus.declare_fifo_subscriber(session, f"{prefix}/from_child")
    out = bus.declare_reliable_publisher(session, f"{prefix}/to_child")
    _wait_until_routed(out)
    out.put(b"still there")
    assert [s.payload.to_bytes() for s in bus.drain(inbox, WAIT_S)] == [b"still there"]


def test_rx_runtime_is_sized_unless_the_user_chose(monkeypatch):
    monkeypatch.delenv("ZENOH_RUNTIME", raising=False)
    assert bus.size_rx_runtime(30) == "(rx: (worker_threads: 32))"
    monkeypatch.delenv("ZENOH_RUNTIME")
    assert bus.size_rx_runtime(0) == f"(rx: (worker_threads: {bus.RX_THREADS_MIN}))"
    monkeypatch.delenv("ZENOH_RUNTIME")
    assert bus.size_rx_runtime(10**6) == f"(rx: (worker_threads: {bus.RX_THREADS_MAX}))"
    monkeypatch.setenv("ZENOH_RUNTIME", "(rx: (worker_threads: 3))")
    assert bus.size_rx_runtime(30) is None and os.environ["ZENOH_RUNTIME"].endswith("3))")
    assert bus.size_robot_runtime() is None and os.environ["ZENOH_RUNTIME"].endswith("3))")
    monkeypatch.delenv("ZENOH_RUNTIME")
    assert bus.size_robot_runtime() == bus.ROBOT_RUNTIME == "(rx: (worker_threads: 1))"


def test_zenoh_errors_lose_their_rust_paths():
    text = "Unable to connect to any of [Single(tcp/127.0.0.1:1)]!  at /root/.cargo/git/x/zenoh/src/a.rs:447."
    assert bus.zenoh_reason(Exception(text)) == "Unable to connect to any of [tcp/127.0.0.1:1]!"


def test_a_hub_for_many_robots_raises_zenohs_session_limits_never_lowers_them():
    """accept_pending and max_sessions fit the robots (docs/lan.md, "Many robots on one
    machine"), and stay at Zenoh's defaults for a small run."""
    import json

    def limits(config):
        return [
            json.loads(config.get_json(f"transport/unicast/{key}"))
            for key in ("accept_pending", "max_sessions")
        ]

    listen = ["tcp/127.0.0.1:7447"]
    assert limits(bus.make_config("router", listen=listen)) == [100, 1000]
    assert limits(bus.make_config("router", listen=listen, clients=30)) == [100, 1000]
    assert limits(bus.make_config("router", listen=listen, clients=1000)) == [1016, 2064]
    with pytest.raises(ValueError, match="clients"):
        bus.hub_limits(-1)


def test_a_hub_takes_more_than_351_sessions():
    """Zenoh's shared-memory negotiation gave a router 351 sessions at most (the 352nd
    handshake: "No available SHM counters"); the project's configs turn it off, so a hub
    takes a fleet of 400 here (1000 robots in `swarm up`), every one heard."""
    port = bus.free_tcp_port()
    endpoint = bus.endpoint("127.0.0.1", port)
    hub = bus.open_session(bus.make_config("router", listen=[endpoint], clients=400))
    inbox = bus.declare_fifo_subscriber(hub, "many/*")
    sessions = []
    try:
        for _ in range(400):
            sessions.append(bus.open_session(bus.make_config("client", connect=[endpoint])))
        for i, session in enumerate(sessions):
            session.put(f"many/{i}", b"here")
        seen, deadline = set(), time.monotonic() + 10
        while len(seen) < 400 and time.monotonic() < deadline:
            seen |= {str(sample.key_expr) for sample in bus.drain(inbox, 0.5)}
        assert seen == {f"many/{i}" for i in range(400)}
    finally:
        for session in sessions:
            session.close()
        inbox.undeclare()
        hub.close()
