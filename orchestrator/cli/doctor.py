"""`swarm doctor`: is this endpoint reachable, and what runs are there? Plain words.

Exit code 0 when every check passed, 1 when one found a problem (each line says
what to do about it), 2 for a bad option.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def doctor(
    connect: Annotated[
        str | None,
        typer.Option(help="The endpoint robots would connect to, e.g. tcp/192.168.1.10:7447."),
    ] = None,
    run_id: Annotated[
        str | None, typer.Option(help="The run you expect there (checks that it is).")
    ] = None,
    listen: Annotated[
        str | None,
        typer.Option(help="Also check that this machine can listen on HOST:PORT (for 'swarm up')."),
    ] = None,
    pki_dir: Annotated[
        Path | None,
        typer.Option(
            "--pki",
            help="A secure run's certificates: probe it as its watcher (give --run-id too).",
        ),
    ] = None,
) -> None:
    """Check an endpoint: reachability, round-trip time, versions, the runs and robots there,
    and the usual failures (wrong address, port in use, firewall, wrong run id, version)."""
    from swarm.environment.bus.session import check_endpoint
    from swarm.orchestrator.cli.connection import check_run_id, parse_host_port, pki_files
    from swarm.orchestrator.emulate.probe import probe

    if connect is None and listen is None:
        raise typer.BadParameter("give --connect ENDPOINT (or --listen HOST:PORT, or both)")
    try:
        if connect is not None:
            check_endpoint(connect, "connect")
    except ValueError as err:
        raise typer.BadParameter(str(err), param_hint="'--connect'") from None
    if run_id is not None:
        check_run_id(run_id)
    if listen is not None:
        parse_host_port(listen, "--listen")
    tls = None if pki_dir is None else pki_files(pki_dir, ["watcher"])
    report = probe(connect, run_id, listen, tls)
    for finding in report.findings:
        mark = "ok " if finding.ok else "!! "
        typer.echo(mark + finding.text)
    if not report.ok:
        raise typer.Exit(1)
    typer.echo(f"all checks passed for {connect or listen}")
