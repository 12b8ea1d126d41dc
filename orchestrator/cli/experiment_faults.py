"""`swarm experiment faults`: robustness curves under every fault kind, results.csv, figures,
REPORT.md with the robustness table."""

from __future__ import annotations

import json
import shlex
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from swarm.orchestrator.cli.experiment import _floats, _names, _policies, app, make_out
from swarm.orchestrator.experiments import faults as fx


@app.command("faults")
def faults(
    out: Annotated[
        Path, typer.Option(help="Directory to write figures, results.csv and REPORT.md to.")
    ],
    runs: Annotated[int, typer.Option(min=1, help="Repetitions per cell.")] = 10,
    robots: Annotated[int, typer.Option(min=1, help="Robots N.")] = 30,
    seed: Annotated[int, typer.Option(min=0, help="Repetition r uses seed + r.")] = 0,
    max_ticks: Annotated[int, typer.Option(min=1, help="Stop a run that has not cleared.")] = 3000,
    algorithms: Annotated[
        str, typer.Option(help="Policies to compare (any registered).")
    ] = "threshold,automata",
    selections: Annotated[str, typer.Option(help="Subset of max,random.")] = "max,random",
    kinds: Annotated[str, typer.Option(help=f"Fault kinds, of {','.join(fx.KINDS)}.")] = ",".join(
        fx.KINDS
    ),
    lambdas: Annotated[
        str, typer.Option(help="Dynamic modes: lambda0 values (alpha 1); '' for none.")
    ] = "10",
    static: Annotated[
        bool, typer.Option("--static/--no-static", help="Include static loads.")
    ] = True,
    emulate: Annotated[
        bool,
        typer.Option(
            "--emulate",
            help="Also run one level of each kind in the process emulator: lockstep (checked "
            "equal to the simulator) and asynchronous.",
        ),
    ] = False,
) -> None:
    """Makespan against loss, loss bursts, crashes (with and without restart) and partitions,
    as ratios to the fault-free and to the fault-aware optimum."""
    plan = fx.FaultPlan(
        algorithms=_policies(algorithms),
        selections=_names(selections, ("max", "random"), "'--selections'"),
        lambdas=tuple(v for v in _floats(lambdas, "'--lambdas'") if v > 0),
        static=static,
        kinds=_names(kinds, tuple(fx.KINDS), "'--kinds'"),
        robots=robots,
        runs=runs,
        seed=seed,
        max_ticks=max_ticks,
    )
    if not plan.cells():
        raise typer.BadParameter("the grid is empty: give --static or some --lambdas")
    make_out(out)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    started = time.perf_counter()
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn())
    with Progress(*columns, console=Console(stderr=True)) as bar:
        task = bar.add_task("simulating", total=len(plan.cells()))

        def progress(what: str, done: int) -> None:
            bar.update(task, advance=done, description=what or "simulating")

        results = fx.simulate_faults(plan, progress)
        differences = fx.emulate_subset(plan, results, out / "logs", progress) if emulate else None
    wall_s = time.perf_counter() - started
    label = f"{robots} robots, {runs} runs"
    figures = fx.write_figures(results, out, label)
    fx.write_csv(results, out / "results.csv")
    header = {
        "command": "swarm " + shlex.join(sys.argv[1:]),
        "backend": "batch simulator" + (" and the process emulator" if emulate else ""),
        "robots": robots,
        "loads": list(plan.loads),
        "runs": runs,
        "seed": seed,
        "wall_s": wall_s,
        "differences": differences,
    }
    (out / "REPORT.md").write_text(fx.report(results, header, figures))
    print(json.dumps({"out": str(out), "wall_s": wall_s, "cells": len(results),
                      "emulated_differences": differences}))  # fmt: skip
    if differences:
        print("swarm: error: lockstep emulation differs from the simulator", file=sys.stderr)
        raise typer.Exit(1)
