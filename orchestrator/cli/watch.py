"""`swarm watch`: the live view of any run, from any host, before or after it has begun."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from swarm.orchestrator.cli import connection as o


def watch(
    connect: Annotated[
        str,
        typer.Option(
            help="The run's hub: tcp/HOST:PORT, where 'swarm up --listen HOST:PORT' listens "
            "(swarm up prints it).",
        ),
    ],
    run_id: Annotated[str, typer.Option(help="The run to watch ('swarm up --run-id').")],
    json_out: Annotated[
        bool,
        typer.Option(
            "--json",
            help="Every status record as one JSON line (about 8 a second); the last, phase "
            "'done', carries the summary.",
        ),
    ] = False,
    foxglove: o.FoxgloveOpt = None,
    wait_s: Annotated[
        float,
        typer.Option(min=0.1, help="How long to wait for the hub and the run to appear."),
    ] = 300.0,
    pki_dir: Annotated[
        Path | None,
        typer.Option(
            "--pki", help="A secure run: connect over tls/ with the watcher's certificate there."
        ),
    ] = None,
) -> None:
    """Watch a run live (loads, robots per task, tick rate, membership, messages, faults) until
    it ends, then print its summary; started before the run, it waits for it."""
    from swarm.environment.bus.session import check_endpoint

    try:
        check_endpoint(connect, "connect")
    except ValueError as err:
        raise typer.BadParameter(str(err), param_hint="'--connect'") from None
    o.check_run_id(run_id)
    tls = None if pki_dir is None else o.pki_files(pki_dir, ["watcher"], connect)
    serve = None if foxglove is None else o.parse_host_port(foxglove, "--foxglove")
    from rich.console import Console

    from swarm.orchestrator.emulate import follow as f
    from swarm.orchestrator.emulate.foxglove import FoxgloveError

    if json_out:
        view = f.JsonView()
    elif Console().is_terminal:
        view = f.LiveView(f"swarm watch — run {run_id} at {connect}", "waiting for the run...")
    else:
        view = f.LinesView(run_id)
    try:
        outcome = f.follow(connect, run_id, view, wait_s=wait_s, foxglove=serve, tls=tls)
    except FoxgloveError as err:
        raise typer.BadParameter(str(err), param_hint="'--foxglove'") from None
    if outcome.error:
        print(f"swarm watch: {outcome.error}", file=sys.stderr)
        raise typer.Exit(1)
    if not json_out:
        from swarm.orchestrator.cli.summaries import print_up_summary

        print_up_summary(outcome.summary, title=f"swarm watch: run {run_id}")
