"""`swarm router`: one Zenoh router per host, for larger labs (docs/lan.md)."""

from __future__ import annotations

from typing import Annotated

import typer

from swarm.orchestrator.cli.connection import LeaseOpt


def router(
    connect: Annotated[
        str, typer.Option(help="The environment's endpoint, e.g. tcp/192.168.1.10:7447.")
    ],
    listen: Annotated[
        str,
        typer.Option(
            help="Where this host's robots connect (then: swarm robot --connect tcp/THIS)."
        ),
    ] = "tcp/127.0.0.1:7448",
    lease_ms: LeaseOpt = None,
    robots: Annotated[
        int, typer.Option(min=1, help="Robots that may connect here (sizes the router).")
    ] = 64,
) -> None:
    """Run a Zenoh router on this host: robots connect to it, it connects to the environment.

    Start it any time (it retries the environment); stop it with Ctrl-C (exit 130)."""
    from swarm.environment.bus.session import check_endpoint
    from swarm.orchestrator.emulate.router import run_router

    for value, role, hint in (
        (connect, "connect", "'--connect'"),
        (listen, "listen", "'--listen'"),
    ):
        try:
            check_endpoint(value, role)
        except ValueError as err:
            raise typer.BadParameter(str(err), param_hint=hint) from None
    raise typer.Exit(run_router(listen, connect, lease_ms, robots))
