"""`swarm pki init`: the certificates and keys of a secure run (mutual TLS, access control)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(help="Certificates for secure runs (swarm up --pki).", no_args_is_help=True)


@app.command("init")
def init(
    directory: Annotated[Path, typer.Argument(help="Where to write them.", show_default=False)],
    robots: Annotated[int, typer.Option(min=1, max=100_000, help="Robots of the run (N).")],
    host: Annotated[
        str | None,
        typer.Option(
            help="Addresses robots will dial the environment at (IP or name, comma-separated); "
            "localhost, 127.0.0.1 and ::1 are always included."
        ),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing authority.")] = False,
) -> None:
    """Write a run's authority (ca.pem) and a certificate and key for env, watcher and each robot."""
    from swarm.environment.errors import PkiError
    from swarm.environment.security import pki

    try:
        hosts = pki.parse_hosts(host)
    except ValueError as err:
        raise typer.BadParameter(str(err), param_hint="'--host'") from None
    try:
        written = pki.init(directory, robots, hosts, force=force)
    except PkiError as err:
        print(f"swarm: error: {err}", file=sys.stderr)
        raise typer.Exit(2) from None
    except OSError as err:
        print(f"swarm: error: cannot write to {directory}: {err.strerror}", file=sys.stderr)
        raise typer.Exit(2) from None
    print(
        f"wrote {len(written)} files to {directory}: ca.pem, env, watcher and robot-0.."
        f"robot-{robots - 1} (keys mode 0600). Give each machine ca.pem and only its own "
        "certificates and keys; keep ca-key.pem off the robots' machines."
    )
