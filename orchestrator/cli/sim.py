"""`swarm sim`: R repetitions of one configuration in the vectorised batch simulator."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated

import typer

from swarm.environment.model.faults import FaultModel
from swarm.orchestrator.cli import fault_options as f
from swarm.orchestrator.cli import options as o
from swarm.orchestrator.sim import simulate
from swarm.orchestrator.sim.summary import sim_summary


def sim(
    algorithm: o.AlgorithmOpt = "threshold",
    selection: o.SelectionOpt = None,
    robots: o.RobotsOpt = 30,
    loads: o.LoadsOpt = "100,200,300,400",
    noise: o.NoiseOpt = 0.005,
    arrivals: o.ArrivalsOpt = None,
    arrival_decay: o.DecayOpt = 1.0,
    runs: Annotated[int, typer.Option(min=1, help="Independent repetitions R.")] = 10,
    seed: o.SeedOpt = 0,
    max_ticks: o.MaxTicksOpt = 10_000,
    sigma: o.SigmaOpt = None,
    theta_min: o.ThetaMinOpt = None,
    theta_max: o.ThetaMaxOpt = None,
    steepness: o.SteepnessOpt = None,
    learning_rate: o.LearningRateOpt = None,
    work_rates: o.WorkRatesOpt = None,
    param: o.ParamOpt = None,
    param_file: o.ParamFileOpt = None,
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
    json_out: Annotated[
        bool, typer.Option("--json", help="Print one JSON object on stdout.")
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option(
            help="With --runs 1: write the run as an MCAP log (the /world topic and per-robot topics)."
        ),
    ] = None,
) -> None:
    """Run R independent repetitions, vectorised over robots and runs, and summarise them."""
    cfg = o.build_config(runs=runs, **o.model_options(locals()))
    model, _ = f.build_faults(**f.fault_options(locals()))
    cfg = cfg.with_(faults=model, timing=f.build_timing(locals()))
    if out is not None and runs != 1:
        raise typer.BadParameter(
            f"writes one run; use it with --runs 1 (got --runs {runs})", param_hint="'--out'"
        )
    started = time.perf_counter()
    if out is not None:
        from swarm.orchestrator.sim.log import write_sim_log

        result = write_sim_log(cfg, out)
    else:
        result = simulate(cfg)
    elapsed = time.perf_counter() - started
    clean = cfg.with_(algorithm="oracle", faults=FaultModel())
    optimum = result if cfg.oracle and not model.any else simulate(clean)
    aware = simulate(cfg.with_(algorithm="oracle")) if model.any else None
    summary = sim_summary(result, optimum, aware)
    summary["wall_s"] = elapsed
    if json_out:
        print(json.dumps(summary))
    else:
        from swarm.orchestrator.cli.summaries import print_sim_summary

        print_sim_summary(summary, out)
