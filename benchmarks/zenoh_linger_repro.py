"""A plain-Zenoh reproduction (no project code) of the close()-linger staircase on a router.

A router in one network namespace, N clients in another (a veth pair between
them), each client holding a liveliness token and a 1 s lease. Then the
clients' link goes down, and the router prints when it sees each token go.
Expected: all N gone ~1 s after the cut. Seen with eclipse-zenoh 1.10.2 and
the default RX runtime (2 threads): two at a time, 10 s apart, because each
expired TCP link is dropped on an RX thread where close() blocks for
SO_LINGER = 10 s (TCP_LINGER_TIMEOUT in zenoh-link-tcp) with unsent data queued.

    sudo python benchmarks/zenoh_linger_repro.py              # Zenoh's default runtime
    sudo ZENOH_RUNTIME='(rx: (worker_threads: 16))' python benchmarks/zenoh_linger_repro.py

Needs root and iproute2; makes namespaces zl-router and zl-clients and removes them.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

CLIENTS = 10
ROUTER_IP, CLIENT_IP, PORT = "10.213.79.1", "10.213.79.2", 7447


def config(mode: str, endpoint: str):
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", f'"{mode}"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5(
        "listen/endpoints" if mode == "router" else "connect/endpoints", f'["{endpoint}"]'
    )
    c.insert_json5("transport/link/tx/lease", "1000")
    return c


def client(i: int) -> None:
    import zenoh

    s = zenoh.open(config("client", f"tcp/{ROUTER_IP}:{PORT}"))
    token = s.liveliness().declare_token(f"repro/alive/{i}")  # noqa: F841 (kept alive)
    pub = s.declare_publisher(f"repro/data/{i}")
    while True:  # some traffic, so the router's side of the link has data in flight
        pub.put(b"x" * 64)
        time.sleep(0.02)


def router() -> None:
    import zenoh

    s = zenoh.open(config("router", f"tcp/{ROUTER_IP}:{PORT}"))
    pubs = [s.declare_publisher(f"repro/to/{i}") for i in range(CLIENTS)]
    seen: dict[str, float] = {}
    gone: dict[str, float] = {}
    sub = s.liveliness().declare_subscriber(  # noqa: F841
        "repro/alive/*",
        lambda x: (gone if x.kind == zenoh.SampleKind.DELETE else seen).__setitem__(
            str(x.key_expr), time.monotonic()
        ),
        history=True,
    )
    data = s.declare_subscriber("repro/to/**", lambda x: None)  # noqa: F841
    while len(seen) < CLIENTS:
        time.sleep(0.05)
    print("all clients up; cutting their link", flush=True)
    cut = time.monotonic()
    subprocess.run(
        ["ip", "netns", "exec", "zl-clients", "ip", "link", "set", "zlc", "down"], check=True
    )
    while len(gone) < CLIENTS and time.monotonic() - cut < 60:
        for p in pubs:  # traffic to the dead link, so its send buffer holds data
            p.put(b"y" * 64)
        time.sleep(0.02)
    for key, t in sorted(gone.items(), key=lambda kv: kv[1]):
        print(f"{key} gone {t - cut:5.2f} s after the cut")
    print(f"{CLIENTS - len(gone)} never seen gone within 60 s")


def main() -> int:
    if sys.argv[1:2] == ["--client"]:
        client(int(sys.argv[2]))
        return 0
    if sys.argv[1:2] == ["--router"]:
        router()
        return 0
    ip = lambda *a: subprocess.run(["ip", *a], check=True)  # noqa: E731
    procs = []
    try:
        ip("netns", "add", "zl-router")
        ip("netns", "add", "zl-clients")
        ip(
            "link",
            "add",
            "zlr",
            "netns",
            "zl-router",
            "type",
            "veth",
            "peer",
            "name",
            "zlc",
            "netns",
            "zl-clients",
        )
        ip("-n", "zl-router", "addr", "add", f"{ROUTER_IP}/30", "dev", "zlr")
        ip("-n", "zl-clients", "addr", "add", f"{CLIENT_IP}/30", "dev", "zlc")
        for ns, dev in (("zl-router", "zlr"), ("zl-clients", "zlc")):
            ip("-n", ns, "link", "set", dev, "up")
            ip("-n", ns, "link", "set", "lo", "up")
        me = [sys.executable, os.path.abspath(__file__)]
        router_proc = subprocess.Popen(["ip", "netns", "exec", "zl-router", *me, "--router"])
        procs.append(router_proc)
        time.sleep(1.0)
        for i in range(CLIENTS):
            procs.append(
                subprocess.Popen(["ip", "netns", "exec", "zl-clients", *me, "--client", str(i)])
            )
        router_proc.wait(120)
    finally:
        for p in procs:
            p.kill()
        for ns in ("zl-router", "zl-clients"):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
