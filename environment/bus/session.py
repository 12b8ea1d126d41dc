"""The one place Zenoh configs, sessions, publishers and subscribers are built.

Robot processes import this module, so it imports only zenoh and the standard
library (no numpy, msgpack, typer or rich). It holds no domain knowledge: key
expressions and payloads belong to the message modules.

Conventions it enforces (from the project's Zenoh field notes):
- multicast scouting off and explicit endpoints; a router never connects out;
- everything a robot must get across goes out with CongestionControl.BLOCK and
  Reliability.RELIABLE; the hub's sends are RELIABLE but DROP, so that one dead
  link cannot stall the tick for everyone (``declare_hub_publisher``, docs/lan.md);
- the hub's Zenoh RX runtime is sized for its links (``size_rx_runtime``): a link
  that expires lingers in close() on an RX thread for 10 s (docs/lan.md);
- subscribers use a FifoChannel drained by the caller's own loop (`drain`, from
  :mod:`swarm.environment.bus.fifo`), never a callback.
"""

from __future__ import annotations

import json
import os
import re
import socket
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

import zenoh

from swarm.environment.bus.fifo import FifoSubscriber, drain
from swarm.environment.bus.owner import close_quietly
from swarm.environment.bus.runtime import (
    ROBOT_RUNTIME,
    RX_THREADS_MAX,
    RX_THREADS_MIN,
    size_robot_runtime,
    size_rx_runtime,
    unlinger_sockets,
)
from swarm.environment.errors import BusError

__all__ = [
    "ROBOT_RUNTIME",
    "RX_THREADS_MAX",
    "RX_THREADS_MIN",
    "BusError",
    "FifoSubscriber",
    "check_endpoint",
    "declare_fifo_subscriber",
    "declare_hub_publisher",
    "declare_liveliness_subscriber",
    "declare_ring_subscriber",
    "declare_reliable_publisher",
    "drain",
    "endpoint",
    "free_tcp_port",
    "hub_limits",
    "make_config",
    "open_session",
    "size_robot_runtime",
    "size_rx_runtime",
    "unlinger_sockets",
]

MODES = ("router", "client", "peer")
PROTOCOLS = ("tcp", "udp", "tls", "quic")
ENDPOINT_FORM = "'<proto>/<host>:<port>' with proto in tcp|udp|tls|quic, e.g. 'tcp/127.0.0.1:7447'"
_ENDPOINT_RE = re.compile(
    r"^(?P<proto>[a-z]+)/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+):(?P<port>\d{1,5})$"
)
_RETRY_FIRST_S = 0.05
_RETRY_MAX_S = 0.5

if TYPE_CHECKING:
    from swarm.environment.security.pki import TlsFiles


# PID of the process that opened a session here; a forked child inherits it.
_opened_in_pid: int | None = None


def endpoint(host: str, port: int, proto: str = "tcp") -> str:
    """`<proto>/<host>:<port>` (tcp, or tls for a secure run), bracketing an IPv6 host."""
    if not 0 <= port <= 65535:
        raise ValueError(f"'port' must be in 0..65535: {port}")
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"
    return check_endpoint(f"{proto}/{host}:{port}", "endpoint")


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bound to port 0, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


HUB_DATA_QUEUE = 16  # batches a hub's link may hold at data priority (Zenoh's default: 2)


def make_config(
    mode: str,
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    lease_ms: int | None = None,
    timestamping: bool = False,
    size_limit: int | None = None,
    tls: TlsFiles | None = None,
    access_control: dict | None = None,
    clients: int | None = None,
) -> zenoh.Config:
    """A Zenoh config for a star on explicit endpoints, multicast scouting off.

    A router must listen and never connects out on its own (no default connect
    endpoints, no gossip autoconnect, no scouting delay); a client must connect
    to a router. The endpoint lists are always written, so Zenoh's default
    listeners (`tcp/[::]:7447` for a router, `tcp/[::]:0` for a peer, which
    advertise every interface) never apply.

    ``size_limit`` (bytes) drops larger incoming puts before they reach this
    process (Zenoh's low_pass_filter). ``tls``: mutual TLS, the listener
    requiring a client certificate from the same CA; endpoints are then
    ``tls/HOST:PORT``. ``access_control``: Zenoh's ACL section, as a dict. ``clients``
    (a router): how many robots may connect; the session limits are raised to fit them
    (``hub_limits``).
    """
    if mode not in MODES:
        raise ValueError(f"'mode' must be one of {'|'.join(MODES)}: {mode!r}")
    listen = _check_endpoints(listen, "listen")
    connect = _check_endpoints(connect, "connect")
    if mode == "router" and not listen:
        raise ValueError("a router needs a listen endpoint, e.g. listen=['tcp/127.0.0.1:7447']")
    if mode == "client" and not connect:
        raise ValueError("a client needs a connect endpoint, e.g. connect=['tcp/127.0.0.1:7447']")
    if lease_ms is not None and (isinstance(lease_ms, bool) or lease_ms < 100):
        raise ValueError(f"'lease_ms' must be an int >= 100: {lease_ms!r}")
    config = zenoh.Config()
    _insert(config, "mode", mode)
    _insert(config, "scouting/multicast/enabled", False)
    _insert(config, "listen/endpoints", listen)
    _insert(config, "connect/endpoints", connect)
    # Nothing here uses shared memory, and its negotiation capped a router at 351 sessions
    # ("No available SHM counters": the 352nd handshake is refused; docs/lan.md)
    _insert(config, "transport/shared_memory/enabled", False)
    if mode == "client":
        # After a lost link a client retries its router 1, 2, 4, 4, ... s apart by default:
        # every second instead, so a robot is back about a second after its cable (docs/lan.md).
        retry = {"period_init_ms": 1000, "period_max_ms": 1000, "period_increase_factor": 2}
        _insert(config, "connect/retry", retry)
    if mode == "router" and clients is not None:
        for key, value in hub_limits(clients).items():
            _insert(config, key, value)
    if mode == "router":
        # Gossip only tells a router about other nodes; never let it dial them. With
        # nothing to scout for, the scouting delay (500 ms) would only slow open().
        _insert(config, "scouting/gossip/autoconnect", {"router": [], "peer": []})
        _insert(config, "scouting/delay", 0)
        # A DROP put waits 1 ms for room in its link's queue, 2 batches by default, and an
        # express put takes a batch of its own: a watcher's link, which carries the world,
        # the status and every robot's choice, lost a world now and then on a loaded host.
        # 16 batches ride out a TX thread kept off the CPU; a dead link still fills them and
        # then costs each put its 1 ms (the batches are allocated only when used).
        _insert(config, "transport/link/tx/queue/size/data", HUB_DATA_QUEUE)
    if lease_ms is not None:
        _insert(config, "transport/link/tx/lease", int(lease_ms))
        # A BLOCK put to a dead link waits this long before the transport is closed (5 s by
        # default): with a short lease, a cut link should not stall the sender longer.
        _insert(
            config,
            "transport/link/tx/queue/congestion_control/block/wait_before_close",
            int(lease_ms) * 1000,
        )
    _insert(config, "timestamping/enabled", bool(timestamping))
    if size_limit is not None:
        flow = {"flows": ["ingress"], "messages": ["put", "delete", "query", "reply"]}
        rule = {"id": "size", **flow, "key_exprs": ["**"], "size_limit": int(size_limit)}
        _insert(config, "low_pass_filter", [rule])
    if tls is not None:
        side = "listen" if mode == "router" else "connect"
        _insert(config, "transport/link/tls/root_ca_certificate", tls.ca)
        _insert(config, f"transport/link/tls/{side}_certificate", tls.certificate)
        _insert(config, f"transport/link/tls/{side}_private_key", tls.private_key)
        # both sides: a listener requires the client's certificate, and a client presents
        # it only with this set (otherwise the handshake fails)
        _insert(config, "transport/link/tls/enable_mtls", True)
    if access_control is not None:
        _insert(config, "access_control", access_control)
    return config


ACCEPT_PENDING_MIN, MAX_SESSIONS_MIN = 100, 1000  # Zenoh 1.10's defaults


def hub_limits(clients: int) -> dict[str, int]:
    """Zenoh's unicast session limits for a hub that ``clients`` robots connect to at once.

    - ``accept_pending`` (default 100): links still in their handshake; past it Zenoh drops
      new ones, and their robots must retry. A fleet's robots connect back to back (the
      forkserver starts them a few ms apart), so: one per robot, plus some.
    - ``max_sessions`` (default 1000): past it Zenoh refuses new sessions. Each robot holds
      one, a robot back from a crash (or a cut link) may open its new one before its old
      one's lease has run out, and watchers, ``swarm doctor`` and per-host routers hold one
      each: twice the robots, plus some.

    Never below Zenoh's defaults (docs/lan.md, "Many robots").
    """
    if isinstance(clients, bool) or not isinstance(clients, int) or clients < 0:
        raise ValueError(f"'clients' must be an int >= 0: {clients!r}")
    return {
        "transport/unicast/accept_pending": max(ACCEPT_PENDING_MIN, clients + 16),
        "transport/unicast/max_sessions": max(MAX_SESSIONS_MIN, 2 * clients + 64),
    }


def open_session(config: zenoh.Config, *, timeout_s: float = 10.0) -> zenoh.Session:
    """Open a session; a client retries until its router is up or `timeout_s` has passed."""
    global _opened_in_pid
    if _opened_in_pid is not None and _opened_in_pid != os.getpid():
        raise BusError(
            "this process was forked from one that had opened a Zenoh session, and zenoh.open() "
            "hangs after a fork; start it with subprocess or a 'spawn' multiprocessing context"
        )
    mode = json.loads(config.get_json("mode"))
    retry_s = _RETRY_FIRST_S
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            session = zenoh.open(config)
        except zenoh.ZError as error:
            remaining_s = deadline - time.monotonic()
            if mode != "client" or remaining_s <= 0:
                raise BusError(_open_failure(config, mode, timeout_s, error)) from error
            time.sleep(min(retry_s, remaining_s))
            retry_s = min(retry_s * 2, _RETRY_MAX_S)
            continue
        _opened_in_pid = os.getpid()
        return session


def declare_reliable_publisher(
    session: zenoh.Session, key: str, *, express: bool = True
) -> zenoh.Publisher:
    """A publisher that blocks rather than drops (BLOCK, RELIABLE); keep the result referenced."""
    return session.declare_publisher(
        key,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
        express=express,
    )


def declare_hub_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A hub's publisher to one robot (or to watchers): RELIABLE, but DROP rather than block.

    A BLOCK put to a dead link waits until ``wait_before_close`` (5 s by default) once the
    link's TCP buffer is full, and the hub's tick loop with it. With DROP a put waits at
    most ``wait_before_drop`` (1 ms) for room in that link's queue; a healthy link, which
    carries one observation per tick, never has a full queue (docs/lan.md).
    """
    return session.declare_publisher(
        key,
        congestion_control=zenoh.CongestionControl.DROP,
        reliability=zenoh.Reliability.RELIABLE,
        express=True,
    )


HUB_PUT = {"congestion_control": zenoh.CongestionControl.DROP}  # session.put(...) by the hub


def declare_fifo_subscriber(
    session: zenoh.Session, key: str, capacity: int = 10000
) -> FifoSubscriber:
    """A subscriber whose handler is a FifoChannel, wrapped for `drain`; keep it referenced."""
    if capacity < 1:
        raise ValueError(f"'capacity' must be >= 1: {capacity}")
    return FifoSubscriber(session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity)))


def declare_ring_subscriber(
    session: zenoh.Session, key: str, capacity: int = 10000
) -> FifoSubscriber:
    """A subscriber whose handler is a RingChannel: when full it drops the oldest sample
    rather than block Zenoh's thread (a FifoChannel does). For watchers, who may lose a
    sample but must never slow the run; drained like a FIFO (`drain`, `take_queued`)."""
    if capacity < 1:
        raise ValueError(f"'capacity' must be >= 1: {capacity}")
    return FifoSubscriber(session.declare_subscriber(key, zenoh.handlers.RingChannel(capacity)))


def declare_liveliness_subscriber(
    session: zenoh.Session, key: str, *, history: bool = True, capacity: int = 10000
) -> FifoSubscriber:
    """Joins (SampleKind.PUT) and leaves (DELETE) of liveliness tokens on `key`, for `drain`.

    With `history=True` the tokens already alive are reported first.
    """
    if capacity < 1:
        raise ValueError(f"'capacity' must be >= 1: {capacity}")
    liveliness = session.liveliness()
    channel = zenoh.handlers.FifoChannel(capacity)
    return FifoSubscriber(liveliness.declare_subscriber(key, channel, history=history))


def check_endpoint(value: object, role: str = "endpoint") -> str:
    """`value` if it is a `<proto>/<host>:<port>` endpoint, else ValueError naming it.

    `role` ("listen", "connect", ...) goes into the message; a connect endpoint
    may not use port 0.
    """
    match = _ENDPOINT_RE.match(value) if isinstance(value, str) else None
    if match is None or match["proto"] not in PROTOCOLS or int(match["port"]) > 65535:
        raise ValueError(f"bad {role} endpoint {value!r}: expected {ENDPOINT_FORM}")
    if role == "connect" and int(match["port"]) == 0:
        raise ValueError(f"bad connect endpoint {value!r}: port 0 only makes sense to listen on")
    return value


def _check_endpoints(endpoints: Sequence[str] | str, role: str) -> list[str]:
    if isinstance(endpoints, str):
        endpoints = [endpoints]
    return [check_endpoint(item, role) for item in endpoints]


def _insert(config: zenoh.Config, key: str, value: object) -> None:
    config.insert_json5(key, json.dumps(value))


def zenoh_reason(error: Exception) -> str:
    """Zenoh's error text without the Rust source path it ends with ("... at /root/.cargo/...
    .rs:447.") and the endpoint wrappers ("Single(tcp/...)")."""
    text = re.sub(r"\s+at /\S+\.rs:\d+\.?", "", str(error)).strip()
    return re.sub(r"Single\(([^)]*)\)", r"\1", text)


def _open_failure(config: zenoh.Config, mode: str, timeout_s: float, error: Exception) -> str:
    if mode == "client":
        targets = _endpoints_of(config, "connect", mode)
        return (
            f"could not reach a Zenoh router at {targets} within {timeout_s:g} s: start the "
            "environment (or the host's 'swarm router') first, or check --connect and that "
            "its port is open ('swarm doctor --connect ...')"
        )
    targets = _endpoints_of(config, "listen", mode)
    return (
        f"could not open a Zenoh {mode} listening on {targets}: is the port already in use "
        "(another environment or router running), or the address not this machine's? pick a "
        f"free port or check --listen ({zenoh_reason(error)})"
    )


def _endpoints_of(config: zenoh.Config, role: str, mode: str) -> str:
    endpoints = json.loads(config.get_json(f"{role}/endpoints"))
    if isinstance(endpoints, dict):  # a mode-dependent value, as in Zenoh's defaults
        endpoints = endpoints.get(mode) or []
    return ", ".join(endpoints) or "(no endpoint)"


def close_all(entities) -> None:
    """Undeclare (or close) each Zenoh entity or object with ``close``; errors do not stop the rest."""
    for entity in entities:
        close_quietly(entity)
