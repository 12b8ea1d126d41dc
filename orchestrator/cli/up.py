"""`swarm up`: one emulated run, every robot its own process (`swarm robot`: robots for a remote run)."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from swarm.environment.errors import ConfigError
from swarm.environment.hub.emulation import Emulation
from swarm.orchestrator.cli import fault_options as f
from swarm.orchestrator.cli import options as o
from swarm.orchestrator.cli.connection import (
    EMU,
    LOOPBACK,
    ConnectionOptions,
    FoxgloveOpt,
    check_run_id,
    parse_host_port,
)
from swarm.orchestrator.cli.groups import grouped
from swarm.orchestrator.config import ORACLE, RunConfig


def _parse_delay(text: str | None) -> tuple[float, float]:
    if text is None:
        return 0.0, 0.0
    try:
        parts = [float(x) for x in text.split(",")]
        if len(parts) not in (1, 2) or min(parts) < 0:
            raise ValueError
    except ValueError:
        raise typer.BadParameter(
            f"expected MEAN or MEAN,JITTER in ms, both >= 0 (e.g. 5,2), got {text!r}",
            param_hint="'--delay-ms'",
        ) from None
    return parts[0], parts[1] if len(parts) == 2 else 0.0


@grouped
def up(
    *,
    seed: o.SeedOpt = RunConfig.seed,
    runs: Annotated[
        int,
        typer.Option(
            min=1,
            max=100_000,
            help="A standing swarm: R runs (seeds seed, seed+1, ...) through the same robot "
            "processes, reset between two runs; each run has its own log, <run-id>-r<k>.mcap.",
        ),
    ] = 1,
    model: o.ModelOptions,
    policy: o.PolicyOptions,
    lockstep: Annotated[
        bool,
        typer.Option(
            help="Wait for every live robot's choice before the next tick.", rich_help_panel=EMU
        ),
    ] = Emulation.lockstep,
    tick_ms: Annotated[
        float,
        typer.Option(
            min=0.1, help="Asynchronous mode: the environment's tick period.", rich_help_panel=EMU
        ),
    ] = Emulation.tick_ms,
    timeout_ms: Annotated[
        float,
        typer.Option(
            min=1,
            help="Lockstep: a robot silent this long counts as idle for the tick.",
            rich_help_panel=EMU,
        ),
    ] = Emulation.timeout_ms,
    faults: f.FaultOptions,
    timing: f.TimingOptions,
    duplicate: Annotated[
        float,
        typer.Option(
            min=0.0,
            max=0.99,
            help="Probability that an observation, or a choice, is delivered twice (the "
            "receivers must not mind).",
            rich_help_panel=EMU,
        ),
    ] = Emulation.duplicate,
    delay_ms: Annotated[
        str | None,
        typer.Option(
            help="Per-message delivery delay on the robot side: MEAN[,JITTER] ms.",
            rich_help_panel=EMU,
        ),
    ] = None,
    log_dir: Annotated[Path, typer.Option(help="Where the run's MCAP log goes.")] = Path("logs"),
    run_id: Annotated[
        str | None,
        typer.Option(help="Name of the run (letters, digits, . _ -); default: time and seed."),
    ] = None,
    listen: Annotated[
        str,
        typer.Option(
            help="HOST:PORT the environment's hub listens on; use a LAN address for robots on other machines.",
            rich_help_panel=EMU,
        ),
    ] = "127.0.0.1:0",
    spawn: Annotated[
        int | None,
        typer.Option(
            min=0,
            help="Robots to start on this machine (default: all); the rest join with 'swarm robot'.",
            rich_help_panel=EMU,
        ),
    ] = None,
    join_timeout_s: Annotated[
        float,
        typer.Option(
            min=1.0,
            help="Give up when the robots have not all joined by then.",
            rich_help_panel=EMU,
        ),
    ] = Emulation.join_timeout_s,
    connection: ConnectionOptions,
    foxglove: FoxgloveOpt = None,
    resume: Annotated[
        Path | None,
        typer.Option(
            help="Carry on the run of this log from its last checkpoint (its environment died); "
            "every other option comes from the log.",
            rich_help_panel=EMU,
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option(help="No live progress display.")] = False,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print the summary as one JSON object.")
    ] = False,
) -> None:
    """Run the process emulator: an environment hub and one OS process per robot, over Zenoh."""
    if resume is not None:
        from swarm.orchestrator.cli.resume import resume_run

        return resume_run(resume, quiet=quiet, json_out=json_out)
    if policy.algorithm == ORACLE:
        raise typer.BadParameter(
            "oracle is a central allocator with no robots of its own; use it in 'swarm sim'",
            param_hint="'--algorithm'",
        )
    cfg, scenario = o.build_config(policy, model, faults, timing, runs=1, seed=seed)
    mean, jitter = _parse_delay(delay_ms)
    try:
        emu = Emulation(
            lockstep=lockstep,
            tick_ms=tick_ms,
            timeout_ms=timeout_ms,
            delay_ms=mean,
            jitter_ms=jitter,
            duplicate=duplicate,
            join_timeout_s=join_timeout_s,
            lease_ms=connection.lease_ms,
            pki_dir=connection.pki_path,
        )
    except ConfigError as err:
        raise typer.BadParameter(o.option_name(str(err))) from None
    run_id = check_run_id(run_id or time.strftime("%Y%m%d-%H%M%S") + f"-s{seed}")
    host, port = parse_host_port(listen, "--listen")
    serve = None if foxglove is None else parse_host_port(foxglove, "--foxglove")
    spawn = model.robots if spawn is None else spawn
    if spawn > model.robots:
        raise typer.BadParameter(
            f"cannot start more robots ({spawn}) than the run has (--robots {model.robots})",
            param_hint="'--spawn'",
        )
    _check_security(connection.pki_dir, spawn, host)  # the certificates of the robots started here
    if runs > 1 and cfg.faults.crashes:
        raise typer.BadParameter(
            "a standing swarm cannot bring crashed robot processes back for the next run; "
            "run a crash schedule as one run per 'swarm up' (leave out --runs)",
            param_hint="'--runs'",
        )
    log_dir.mkdir(parents=True, exist_ok=True)
    names = [run_id] if runs == 1 else [f"{run_id}-r{k}" for k in range(runs)]
    log_paths = [log_dir / f"{name}.mcap" for name in names]
    for name, log_path in zip(names, log_paths, strict=True):
        if log_path.exists():
            raise typer.BadParameter(log_exists(log_dir, name), param_hint="'--run-id'")
    from swarm.orchestrator.emulate.foxglove import FoxgloveError
    from swarm.orchestrator.emulate.run import run_standing

    try:
        summaries = run_standing(
            [cfg.with_(seed=seed + k) for k in range(runs)],
            emu,
            run_id=run_id,
            host=host,
            port=port,
            spawn=spawn,
            log_paths=log_paths,
            live=not quiet and not json_out,
            foxglove=serve,
            scenario=scenario,
        )
    except FoxgloveError as err:
        raise typer.BadParameter(str(err), param_hint="'--foxglove'") from None
    from swarm.orchestrator.cli.summaries import finish_standing, finish_up

    if runs == 1:
        finish_up(summaries[0], json_out)
    else:
        finish_standing(summaries, runs, json_out)


def log_exists(log_dir: Path, run_id: str) -> str:
    """Why a run may not reuse ``run_id`` here, and a free one to use instead."""
    n = 2
    while (log_dir / f"{run_id}-{n}.mcap").exists():
        n += 1
    return (
        f"{log_dir / (run_id + '.mcap')} exists already and is never overwritten: choose "
        f"another run id on every machine (e.g. --run-id {run_id}-{n}), or another --log-dir; "
        f"to continue that run after its environment died: swarm up --resume "
        f"{log_dir / (run_id + '.mcap')}"
    )


def _check_security(pki_dir: Path | None, spawn: int, host: str) -> None:
    """A secure run needs the certificates of everyone started here; an open one on a
    network gets a warning."""
    if pki_dir is None:
        if host not in LOOPBACK:
            print(
                f"swarm: warning: listening on {host} without --pki: anyone who can reach it "
                "can join the run, read its configuration and send it anything; see "
                "docs/security.md for a secure run",
                file=sys.stderr,
            )
        return
    from swarm.environment.errors import PkiError
    from swarm.environment.security import pki

    try:
        pki.check_run(pki_dir, spawn)
    except PkiError as err:
        raise typer.BadParameter(str(err), param_hint="'--pki'") from None
