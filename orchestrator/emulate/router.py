"""A Zenoh router for one host of a lab: its robots connect to it, it connects to the hub.

The rmw_zenoh pattern: one router per machine, every local process a client of
it, routers linked to each other. The environment then has one link per host
rather than one per robot: a cut host costs it one link (and one expired
link's close), and a hundred robots on a host open a hundred sockets to the
local router, not across the LAN. It forwards everything; it decides nothing
and reads nothing (a Python session in router mode is a real Zenoh router).
"""

from __future__ import annotations

import sys
import time

from swarm.environment.bus import session as bus

UNLINGER_EVERY_S = 1.0


def run_router(listen: str, connect: str, lease_ms: int | None, robots: int) -> int:
    """Route until interrupted (130); 3 if it cannot listen. ``robots``: how many may
    connect here, to size Zenoh's RX runtime (docs/lan.md)."""
    bus.size_rx_runtime(robots + 1)
    config = bus.make_config("router", listen=[listen], connect=[connect], lease_ms=lease_ms)
    try:
        session = bus.open_session(config)
    except bus.BusError as err:
        print(f"swarm router: {err}", file=sys.stderr)
        return 3
    print(f"swarm router: robots here connect to {listen}; routing to {connect}", file=sys.stderr)
    try:
        while True:
            bus.unlinger_sockets()  # a dead link's close() never blocks a worker (docs/lan.md)
            time.sleep(UNLINGER_EVERY_S)
    except KeyboardInterrupt:
        return 130
    finally:
        session.close()
