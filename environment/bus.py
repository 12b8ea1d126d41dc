"""The one place Zenoh configs, sessions, publishers and subscribers are built.

Robot processes import this module, so it imports only zenoh and the standard
library (no numpy, msgpack, typer or rich). It holds no domain knowledge: key
expressions and payloads belong to the message modules.

Conventions it enforces (from the project's Zenoh field notes):
- multicast scouting off and explicit endpoints; a router never connects out;
- everything that must arrive goes out with CongestionControl.BLOCK and
  Reliability.RELIABLE;
- subscribers use a FifoChannel drained by the caller's own loop (`drain`), never
  a callback.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import queue
import re
import socket
import threading
import time
import weakref
from collections.abc import Sequence

import zenoh

__all__ = [
    "BusError",
    "FifoSubscriber",
    "check_endpoint",
    "declare_fifo_subscriber",
    "declare_liveliness_subscriber",
    "declare_reliable_publisher",
    "drain",
    "endpoint",
    "free_tcp_port",
    "make_config",
    "open_session",
]

MODES = ("router", "client", "peer")
PROTOCOLS = ("tcp", "udp", "tls", "quic")
ENDPOINT_FORM = "'<proto>/<host>:<port>' with proto in tcp|udp|tls|quic, e.g. 'tcp/127.0.0.1:7447'"
_ENDPOINT_RE = re.compile(
    r"^(?P<proto>[a-z]+)/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+):(?P<port>\d{1,5})$"
)
_RETRY_FIRST_S = 0.05
_RETRY_MAX_S = 0.5
_SIGNAL_CHECK_S = 0.2  # longest a timed wait goes without looking for Ctrl-C
_PUMP_JOIN_S = 1.0
_CLOSED = object()  # handed over by a pump whose channel was closed

# PID of the process that opened a session here; a forked child inherits it.
_opened_in_pid: int | None = None
# Subscribers with a pump, and the pumps still running: stopped at exit (see _stop_pumps).
_pumped: weakref.WeakSet[FifoSubscriber] = weakref.WeakSet()
_pumps: set[threading.Thread] = set()


class BusError(Exception):
    """A Zenoh session or entity could not be set up or used; the message says what to do."""


def endpoint(host: str, port: int) -> str:
    """`tcp/<host>:<port>`, bracketing an IPv6 host."""
    if not 0 <= port <= 65535:
        raise ValueError(f"'port' must be in 0..65535: {port}")
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"
    return check_endpoint(f"tcp/{host}:{port}", "endpoint")


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bound to port 0, then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def make_config(
    mode: str,
    *,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    lease_ms: int | None = None,
    timestamping: bool = False,
) -> zenoh.Config:
    """A Zenoh config for a star on explicit endpoints, multicast scouting off.

    A router must listen and never connects out on its own (no default connect
    endpoints, no gossip autoconnect, no scouting delay); a client must connect
    to a router. The endpoint lists are always written, so Zenoh's default
    listeners (`tcp/[::]:7447` for a router, `tcp/[::]:0` for a peer, which
    advertise every interface) never apply.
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
    if mode == "router":
        # Gossip only tells a router about other nodes; never let it dial them. With
        # nothing to scout for, the scouting delay (500 ms) would only slow open().
        _insert(config, "scouting/gossip/autoconnect", {"router": [], "peer": []})
        _insert(config, "scouting/delay", 0)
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
    return config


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


def declare_fifo_subscriber(
    session: zenoh.Session, key: str, capacity: int = 10000
) -> FifoSubscriber:
    """A subscriber whose handler is a FifoChannel, wrapped for `drain`; keep it referenced."""
    if capacity < 1:
        raise ValueError(f"'capacity' must be >= 1: {capacity}")
    return FifoSubscriber(session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity)))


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


class FifoSubscriber:
    """A zenoh Subscriber on a FifoChannel, plus what `drain` needs to wait with a timeout.

    Zenoh 1.10's `Handler.recv()` has no timeout and `try_recv()` never blocks, so
    a timed wait would mean polling. Instead a helper thread (the pump), started
    on the first timed wait, blocks in `recv()` (which releases the GIL) only while
    `drain` is waiting ("armed") and hands that one sample over; `drain` then takes
    the rest with `try_recv()`. The channel has one reader at a time, so order is
    kept, and an idle wait costs no CPU. Drain it from one thread only.

    The pump holds no reference to this object: dropping it undeclares the
    subscriber (as for a zenoh Subscriber) and ends the pump.
    """

    __slots__ = (
        "subscriber",
        "key",
        "_handler",
        "_armed",
        "_arm",
        "_stop",
        "_handoff",
        "_pump",
        "_closed",
        "__weakref__",
    )

    def __init__(self, subscriber: zenoh.Subscriber) -> None:
        self.subscriber = subscriber  # dropping it would undeclare it
        self.key = str(subscriber.key_expr)  # the subscriber's own raises once undeclared
        self._handler = subscriber.handler
        self._armed = False  # set by drain when it arms the pump, cleared when it takes the sample
        self._arm = threading.Lock()  # a binary semaphore: released once per arming
        self._arm.acquire()
        self._stop = threading.Event()
        self._handoff: queue.SimpleQueue[object] = queue.SimpleQueue()
        self._pump: threading.Thread | None = None
        self._closed = False

    def undeclare(self) -> None:
        """Undeclare the subscriber and end the pump."""
        _stop_pump(self._arm, self._stop)
        self.subscriber.undeclare()

    def __enter__(self) -> FifoSubscriber:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.undeclare()

    def wait_first(self, timeout_s: float | None) -> zenoh.Sample | None:
        """The next sample, waiting up to `timeout_s` (None: for ever); None if none came."""
        if self._closed:
            raise self._closed_error()
        if not self._armed:
            sample = self._try_recv()
            if self._closed:
                raise self._closed_error()
            if sample is not None or (timeout_s is not None and timeout_s <= 0):
                return sample
            if timeout_s is None:
                return self._recv()
            self._start_pump()
            self._armed = True
            self._arm.release()
        item = self._take_handoff(timeout_s)
        if item is None:
            return None  # the pump stays armed; its sample comes out of the next wait
        # Cleared here, not in the pump: the pump has left recv() once it has handed over.
        self._armed = False
        if item is _CLOSED:
            self._closed = True
            raise self._closed_error()
        return item

    def _take_handoff(self, timeout_s: float | None) -> object | None:
        # Waits in slices: a signal caught by another thread (Zenoh runs several) does not
        # wake this one, but Python runs its handler here when the slice ends.
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            slice_s = _SIGNAL_CHECK_S
            if deadline is not None:
                slice_s = min(slice_s, max(deadline - time.monotonic(), 0.0))
            try:
                return self._handoff.get(timeout=slice_s)
            except queue.Empty:
                if deadline is not None and time.monotonic() >= deadline:
                    return None

    def take_queued(self, samples: list[zenoh.Sample]) -> list[zenoh.Sample]:
        """Append every sample already queued, without blocking."""
        while (sample := self._try_recv()) is not None:
            samples.append(sample)
        return samples

    def _try_recv(self) -> zenoh.Sample | None:
        try:
            return self._handler.try_recv()
        except zenoh.ZError:  # "channel is empty and closed"
            self._closed = True
            return None

    def _recv(self) -> zenoh.Sample:
        # Blocks in this thread; Zenoh checks for signals while waiting, so Ctrl-C still works.
        try:
            return self._handler.recv()
        except zenoh.ZError as error:
            self._closed = True
            raise self._closed_error() from error

    def _start_pump(self) -> None:
        if self._pump is None:
            args = (self._handler, self._arm, self._stop, self._handoff)
            self._pump = threading.Thread(
                target=_run_pump, args=args, name=f"bus-drain:{self.key}", daemon=True
            )
            _pumps.add(self._pump)
            _pumped.add(self)
            self._pump.start()
            weakref.finalize(self, _stop_pump, self._arm, self._stop)

    def _closed_error(self) -> BusError:
        return BusError(
            f"subscriber on '{self.key}' is closed (undeclared, or its session was closed)"
        )


def _run_pump(handler, arm: threading.Lock, stop: threading.Event, handoff) -> None:
    try:
        while True:
            arm.acquire()
            if stop.is_set():
                return
            try:
                sample = handler.recv()
            except zenoh.ZError:
                handoff.put(_CLOSED)
                return
            handoff.put(sample)
    finally:
        _pumps.discard(threading.current_thread())


def _stop_pump(arm: threading.Lock, stop: threading.Event) -> None:
    stop.set()
    # Wakes a pump that is not armed (an armed one ends with its channel); a RuntimeError
    # means the lock is already released and the pump is about to see `stop`.
    with contextlib.suppress(RuntimeError):
        arm.release()


@atexit.register
def _stop_pumps() -> None:
    """End every pump before the interpreter finalizes.

    A daemon thread that wakes in Zenoh's recv() during finalization is unwound
    through Rust frames by pthread_exit, which aborts the process ("FATAL:
    exception not rethrown", SIGABRT); this was seen on Ctrl-C of 100 robots.
    """
    for subscriber in list(_pumped):
        with contextlib.suppress(zenoh.ZError):  # its session may be closed already
            subscriber.undeclare()
    for pump in list(_pumps):
        pump.join(_PUMP_JOIN_S)


def drain(subscriber: FifoSubscriber, timeout_s: float | None) -> list[zenoh.Sample]:
    """Wait up to `timeout_s` for a first sample, then take all already queued; [] on timeout.

    `timeout_s=None` waits for ever in the calling thread, one thread hand-over
    cheaper than a timed wait (see FifoSubscriber); Ctrl-C interrupts either.
    Raises BusError once the subscriber is closed and empty.
    """
    first = subscriber.wait_first(timeout_s)
    if first is None:
        return []
    return subscriber.take_queued([first])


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


_check_endpoint = check_endpoint  # the name callers used before it was public


def _check_endpoints(endpoints: Sequence[str] | str, role: str) -> list[str]:
    if isinstance(endpoints, str):
        endpoints = [endpoints]
    return [check_endpoint(item, role) for item in endpoints]


def _insert(config: zenoh.Config, key: str, value: object) -> None:
    config.insert_json5(key, json.dumps(value))


def _open_failure(config: zenoh.Config, mode: str, timeout_s: float, error: Exception) -> str:
    if mode == "client":
        targets = _endpoints_of(config, "connect", mode)
        return (
            f"could not reach a Zenoh router at {targets} within {timeout_s:g} s: start the "
            f"environment (the hub) first, or check --connect ({error})"
        )
    targets = _endpoints_of(config, "listen", mode)
    return (
        f"could not open a Zenoh {mode} listening on {targets}: is the port already in use "
        f"(another environment running)? pick a free port or check --listen ({error})"
    )


def _endpoints_of(config: zenoh.Config, role: str, mode: str) -> str:
    endpoints = json.loads(config.get_json(f"{role}/endpoints"))
    if isinstance(endpoints, dict):  # a mode-dependent value, as in Zenoh's defaults
        endpoints = endpoints.get(mode) or []
    return ", ".join(endpoints) or "(no endpoint)"


def close_all(entities) -> None:
    """Undeclare (or close) each Zenoh entity or object with ``close``; errors do not stop the rest."""
    for entity in entities:
        with contextlib.suppress(Exception):  # closing anyway; the session's close does the rest
            (entity.close if hasattr(entity, "close") else entity.undeclare)()
