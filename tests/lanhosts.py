"""Test hosts made of network namespaces: a lab LAN on one machine, removed afterwards.

``LabHosts(n)`` makes ``n`` namespaces (hosts ``a``, ``b``, ``c``, ...), each
with one veth link to a bridge that lives in a namespace of its own (the switch),
on addresses that exist only inside them (``10.213.78.1``, ``.2``, ...). Nothing
is added to the machine's own namespace. ``cut(host)`` and ``restore(host)`` take
a host's link down and up; ``lossy(host, p)`` drops a fraction ``p`` of its
packets each way with iptables, inside that host only. ``close()`` kills every
process still in the namespaces and deletes them (rules go with them), and is
safe to call twice; use it as a context manager.

Shared by the multi-host tests (``tests/e2e/test_lan*.py``) and
``benchmarks/bench_lan.py``. Needs root and iproute2; ``unavailable()`` says why not.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import uuid

SUBNET = "10.213.78"


def unavailable() -> str | None:
    """Why namespace hosts cannot be made here, or None if they can (tried for real)."""
    if os.geteuid() != 0:
        return "needs root to make network namespaces"
    if shutil.which("ip") is None:
        return "needs iproute2 (ip) to make network namespaces"
    probe = f"swarm-probe-{uuid.uuid4().hex[:6]}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"cannot make a network namespace here: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


class LabHosts:
    def __init__(self, n: int = 3) -> None:
        self.tag = uuid.uuid4().hex[:6]
        self.switch = f"swarm-sw-{self.tag}"
        self.names = [chr(ord("a") + i) for i in range(n)]
        self.ns = {h: f"swarm-{h}-{self.tag}" for h in self.names}
        self.addr = {h: f"{SUBNET}.{i + 1}" for i, h in enumerate(self.names)}
        self.dev = {h: f"v{h}{self.tag}" for h in self.names}  # the host's end of its link
        self._made: list[str] = []
        try:
            self._make()
        except BaseException:
            self.close()
            raise

    def _add_ns(self, ns: str) -> None:
        _ip("netns", "add", ns)
        self._made.append(ns)
        _ip("-n", ns, "link", "set", "lo", "up")

    def _make(self) -> None:
        self._add_ns(self.switch)
        _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.switch, "link", "set", "br0", "up")
        for h in self.names:
            self._add_ns(self.ns[h])
            port = f"p{h}{self.tag}"
            _ip("link", "add", self.dev[h], "netns", self.ns[h], "type", "veth", "peer", "name", port, "netns", self.switch)  # fmt: skip
            _ip("-n", self.switch, "link", "set", port, "master", "br0")
            _ip("-n", self.switch, "link", "set", port, "up")
            _ip("-n", self.ns[h], "addr", "add", f"{self.addr[h]}/24", "dev", self.dev[h])
            _ip("-n", self.ns[h], "link", "set", self.dev[h], "up")

    def exec_prefix(self, host: str) -> list[str]:
        return ["ip", "netns", "exec", self.ns[host]]

    def cut(self, host: str) -> None:
        """Pull the host's cable: its link goes down (its sockets see nothing more)."""
        _ip("-n", self.ns[host], "link", "set", self.dev[host], "down")

    def restore(self, host: str) -> None:
        _ip("-n", self.ns[host], "link", "set", self.dev[host], "up")

    def lossy(self, host: str, probability: float) -> None:
        """Drop ``probability`` of the host's packets each way (iptables, inside the host);
        needs iptables (Debian's package of that name)."""
        for chain in ("INPUT", "OUTPUT"):
            subprocess.run(
                [*self.exec_prefix(host), "iptables", "-A", chain, "-m", "statistic",
                 "--mode", "random", "--probability", str(probability), "-j", "DROP"],
                check=True, capture_output=True, text=True,
            )  # fmt: skip

    def lossless(self, host: str) -> None:
        """Remove the host's iptables rules (they also go with the namespace)."""
        for chain in ("INPUT", "OUTPUT"):
            subprocess.run([*self.exec_prefix(host), "iptables", "-F", chain], capture_output=True)

    def pids(self) -> list[int]:
        out = []
        for ns in self._made:
            listed = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True)
            out += [int(p) for p in listed.stdout.split()]
        return out

    def close(self) -> None:
        for pid in self.pids():
            subprocess.run(["kill", "-9", str(pid)], capture_output=True)
        for ns in reversed(self._made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        self._made.clear()

    def __enter__(self) -> LabHosts:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
