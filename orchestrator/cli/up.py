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
from swarm.orchestrator.config import ORACLE

EMU = "Emulation"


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


PkiOpt = Annotated[
    Path | None,
    typer.Option(
        "--pki",
        help="A secure run: mutual TLS and access control with the certificates in this "
        "directory (swarm pki init).",
        rich_help_panel=EMU,
    ),
]
LOOPBACK = ("127.0.0.1", "localhost", "::1", "[::1]")

LeaseOpt = Annotated[
    int | None,
    typer.Option(
        min=100,
        max=600_000,
        help="Zenoh lease in ms: how soon a dead link (a cut cable) is seen; Zenoh's default is 10000.",
        rich_help_panel=EMU,
    ),
]


def up(
    robots: o.RobotsOpt = 30,
    algorithm: o.AlgorithmOpt = "threshold",
    selection: o.SelectionOpt = None,
    loads: o.LoadsOpt = "100,200,300,400",
    noise: o.NoiseOpt = 0.005,
    arrivals: o.ArrivalsOpt = None,
    arrival_decay: o.DecayOpt = 1.0,
    seed: o.SeedOpt = 0,
    runs: Annotated[
        int,
        typer.Option(
            min=1,
            max=100_000,
            help="A standing swarm: R runs (seeds seed, seed+1, ...) through the same robot "
            "processes, reset between two runs; each run has its own log, <run-id>-r<k>.mcap.",
        ),
    ] = 1,
    max_ticks: o.MaxTicksOpt = 10_000,
    sigma: o.SigmaOpt = None,
    theta_min: o.ThetaMinOpt = None,
    theta_max: o.ThetaMaxOpt = None,
    steepness: o.SteepnessOpt = None,
    learning_rate: o.LearningRateOpt = None,
    work_rates: o.WorkRatesOpt = None,
    param: o.ParamOpt = None,
    param_file: o.ParamFileOpt = None,
    lockstep: Annotated[
        bool,
        typer.Option(
            help="Wait for every live robot's choice before the next tick.", rich_help_panel=EMU
        ),
    ] = False,
    tick_ms: Annotated[
        float,
        typer.Option(
            min=0.1, help="Asynchronous mode: the environment's tick period.", rich_help_panel=EMU
        ),
    ] = 20.0,
    timeout_ms: Annotated[
        float,
        typer.Option(
            min=1,
            help="Lockstep: a robot silent this long counts as idle for the tick.",
            rich_help_panel=EMU,
        ),
    ] = 1000.0,
    loss: f.LossOpt = None,
    burst: f.BurstOpt = None,
    partition: f.PartitionOpt = None,
    crash: f.CrashOpt = None,
    restart: f.RestartOpt = None,
    faults_file: f.FaultsFileOpt = None,
    obs_lag: f.ObsLagOpt = 0,
    act_lag: f.ActLagOpt = 0,
    on_silence: f.OnSilenceOpt = "persist",
    max_staleness: f.MaxStalenessOpt = None,
    duplicate: Annotated[
        float,
        typer.Option(
            min=0.0,
            max=0.99,
            help="Probability that an observation, or a choice, is delivered twice (the "
            "receivers must not mind).",
            rich_help_panel=EMU,
        ),
    ] = 0.0,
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
    ] = 60.0,
    lease_ms: LeaseOpt = None,
    pki_dir: PkiOpt = None,
    foxglove: o.FoxgloveOpt = None,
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
    if algorithm == ORACLE:
        raise typer.BadParameter(
            "oracle is a central allocator with no robots of its own; use it in 'swarm sim'",
            param_hint="'--algorithm'",
        )
    cfg = o.build_config(runs=1, **o.model_options(locals()))
    model, scenario = f.build_faults(**f.fault_options(locals()))
    cfg = cfg.with_(faults=model, timing=f.build_timing(locals()))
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
            lease_ms=lease_ms,
            pki_dir=None if pki_dir is None else str(pki_dir.resolve()),
        )
    except ConfigError as err:
        raise typer.BadParameter(o.option_name(str(err))) from None
    run_id = o.check_run_id(run_id or time.strftime("%Y%m%d-%H%M%S") + f"-s{seed}")
    host, port = o.parse_host_port(listen, "--listen")
    serve = None if foxglove is None else o.parse_host_port(foxglove, "--foxglove")
    spawn = robots if spawn is None else spawn
    if spawn > robots:
        raise typer.BadParameter(
            f"cannot start more robots ({spawn}) than the run has (--robots {robots})",
            param_hint="'--spawn'",
        )
    _check_security(pki_dir, spawn, host)  # the certificates of the robots started here
    if runs > 1 and getattr(model, "crashes", ()):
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
