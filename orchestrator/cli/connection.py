"""The options of a run's connections, shared by `swarm up`, `robot`, `router`, `watch` and
`doctor`: the Zenoh lease, the secure run's certificates (:class:`ConnectionOptions`),
Foxglove, and the checks of run ids, endpoints and PKI files."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from swarm.environment.hub.emulation import Emulation
from swarm.orchestrator.emulate.foxglove import DEFAULT_BIND

EMU = "Emulation"
LOOPBACK = ("127.0.0.1", "localhost", "::1", "[::1]")

PkiOpt = Annotated[
    Path | None,
    typer.Option(
        "--pki",
        help="A secure run: mutual TLS and access control with the certificates in this "
        "directory (swarm pki init).",
        rich_help_panel=EMU,
    ),
]
LeaseOpt = Annotated[
    int | None,
    typer.Option(
        min=100,
        max=600_000,
        help="Zenoh lease in ms: how soon a dead link (a cut cable) is seen; Zenoh's default is 10000.",
        rich_help_panel=EMU,
    ),
]


@dataclass(frozen=True)
class ConnectionOptions:
    """How a process holds its link to the run: the Zenoh lease, and a secure run's PKI."""

    lease_ms: LeaseOpt = Emulation.lease_ms
    pki_dir: PkiOpt = None

    @property
    def pki_path(self) -> str | None:
        """The PKI directory as an absolute path, as the processes are given it."""
        return None if self.pki_dir is None else str(self.pki_dir.resolve())


_HOST_PORT = re.compile(r"^(?P<host>[A-Za-z0-9.\-]+|\[[0-9A-Fa-f:]+\]):(?P<port>\d{1,5})$")


def check_run_id(run_id: str) -> str:
    from swarm.environment.wire.protocol import check_run_id as check

    try:
        return check(run_id)
    except ValueError as err:
        raise typer.BadParameter(str(err), param_hint="'--run-id'") from None


def pki_files(pki_dir: Path, names: list[str], connect: str | None = None):
    """The TLS files of each of ``names`` in a run's PKI directory (those of the first are
    returned); a usage error naming --pki if one is missing, or --connect if ``connect`` is
    not a TLS endpoint (a secure run is reached over TLS only)."""
    from swarm.environment.errors import PkiError
    from swarm.environment.security import pki

    try:
        files = [pki.files(pki_dir, name) for name in names]
    except PkiError as err:
        raise typer.BadParameter(str(err), param_hint="'--pki'") from None
    if connect is not None and not connect.startswith("tls/"):
        raise typer.BadParameter(
            f"a secure run is reached over TLS: use tls/HOST:PORT, got {connect!r}",
            param_hint="'--connect'",
        )
    return files[0] if files else None


def parse_host_port(text: str, option: str) -> tuple[str, int]:
    """``HOST:PORT`` (an IPv6 host in brackets) to (host, port); a usage error names ``option``."""
    match = _HOST_PORT.match(text)
    if match is None or int(match["port"]) > 65535:
        raise typer.BadParameter(
            f"expected HOST:PORT such as 127.0.0.1:7447 (port 0: any free one), got {text!r}",
            param_hint=f"'{option}'",
        )
    return match["host"].strip("[]"), int(match["port"])


FOXGLOVE_DEFAULT = DEFAULT_BIND
FoxgloveOpt = Annotated[
    str | None,
    typer.Option(
        metavar="[HOST:PORT]",
        help="Serve the run live over the Foxglove WebSocket protocol (Foxglove, Lichtblick: "
        f"open a connection to ws://HOST:PORT); alone: {FOXGLOVE_DEFAULT}, loopback only. "
        "Channels and schemas as in the run's log.",
        show_default=False,
    ),
]
