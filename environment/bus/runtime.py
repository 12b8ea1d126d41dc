"""Zenoh's threads and its links' linger, set before and after a session opens.

How many RX threads a process's Zenoh runtime gets (the hub: one per link it may lose at
once; a robot: one for its one link), and turning ``SO_LINGER`` off on its TCP links so
that closing a dead one never blocks a runtime thread (docs/lan.md). Standard library only.
"""

from __future__ import annotations

import os
import socket
import stat
import struct

RX_THREADS_MIN, RX_THREADS_MAX = 4, 256
ROBOT_RUNTIME = "(rx: (worker_threads: 1))"


def size_robot_runtime() -> str | None:
    """One RX thread for a robot's one link (Zenoh's default is 2), unless ZENOH_RUNTIME is
    set already; returns what was set. Before the process opens its session.

    Measured, 30 floor robots in lockstep (benchmarks/bench_emulator.py ``--measure floor``):
    a second RX worker only wakes to steal the one link's reads, and those thread switches
    cost each robot about a sixth of its CPU per tick (0.31-0.32 ms against 0.26-0.28, ticks
    130 against 149 a second). A dead link's close() can no longer block the only worker for
    its linger: the robot turns linger off on its sockets (``unlinger_sockets``) once its
    link is up, and after each welcome.
    """
    if "ZENOH_RUNTIME" in os.environ:
        return None
    os.environ["ZENOH_RUNTIME"] = ROBOT_RUNTIME
    return ROBOT_RUNTIME


def size_rx_runtime(links: int) -> str | None:
    """Give Zenoh's RX runtime one thread per link the hub may lose at once (``links``,
    bounded by RX_THREADS_MIN..MAX), unless ZENOH_RUNTIME is set already; returns what was
    set. Must run before the process opens its first session (the runtime is built then).

    Zenoh sets SO_LINGER 10 s on every TCP link and drops an expired link on an RX
    thread, where close() then blocks for up to 10 s; with Zenoh's 2 RX threads, ten
    links cut at once expire two at a time, 10 s apart, and the hub reads nothing from
    anyone meanwhile (docs/lan.md, measured).
    """
    if "ZENOH_RUNTIME" in os.environ:
        return None
    threads = max(RX_THREADS_MIN, min(RX_THREADS_MAX, int(links) + 2))
    os.environ["ZENOH_RUNTIME"] = f"(rx: (worker_threads: {threads}))"
    return os.environ["ZENOH_RUNTIME"]


def unlinger_sockets() -> int:
    """Turn SO_LINGER off on this process's TCP sockets (Zenoh's links); returns how many.

    Zenoh sets a 10 s linger on each link, so the close() of a link to a dead peer, which
    Zenoh does on a runtime worker, blocks that worker up to 10 s; tasks queued behind it
    (other links' lease checks) wait too, however many workers there are. With linger off,
    close() returns at once and the kernel still sends what it can. Linux (/proc) only; a
    no-op elsewhere. Each socket is reached through a duplicate of its descriptor, never
    closed under Zenoh. A socket this function turned linger off on (its descriptor and
    inode), or that is no TCP link, is passed over later: a hub with 1000 links visits
    each once, not once per join (the scan was a third of the hub's time while 800 robots
    joined, py-spy). One found with linger off is looked at again: Zenoh may not have
    set it yet (a link just accepted).
    """
    try:
        fds = [int(fd) for fd in os.listdir("/proc/self/fd")]
    except OSError:
        return 0
    off = struct.pack("ii", 0, 0)
    done = 0
    seen = {}
    for fd in fds:
        try:
            status = os.fstat(fd)
            if not stat.S_ISSOCK(status.st_mode):
                continue
            if _settled.get(fd) == status.st_ino:
                seen[fd] = status.st_ino  # Zenoh sets linger once, when it makes the link
                continue
            with socket.socket(fileno=os.dup(fd)) as sock:
                if sock.type != socket.SOCK_STREAM or sock.family not in _INET:
                    seen[fd] = status.st_ino
                    continue
                onoff, _ = struct.unpack(
                    "ii", sock.getsockopt(socket.SOL_SOCKET, socket.SO_LINGER, 8)
                )
                if onoff:  # (Linux keeps the seconds after it is turned off: (0, 10))
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, off)
                    seen[fd] = status.st_ino
                    done += 1
        except OSError:
            continue  # closed meanwhile, or not ours to change
    _settled.clear()
    _settled.update(seen)  # (a descriptor closed since is forgotten; a reused one differs)
    return done


_settled: dict[int, int] = {}  # descriptor -> inode: linger turned off here, or no TCP link


_INET = (socket.AF_INET, socket.AF_INET6)
