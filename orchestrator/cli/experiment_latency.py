"""`swarm experiment latency`: makespan against round trip / tick period, the simulator's lag
model and asynchronous emulation side by side; results.csv, figures, REPORT.md."""

from __future__ import annotations

import json
import math
import shlex
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from swarm.orchestrator.cli.experiment import _names, _policies, app, make_out
from swarm.orchestrator.cli.options import parse_loads
from swarm.orchestrator.experiments import latency as lx


def _levels(text: str, option: str) -> tuple[float, ...]:
    """Comma-separated round trips in tick periods, each in [0, MAX_RHO], sorted, unique."""
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise typer.BadParameter(
            f"expected comma-separated numbers, got {text!r}", param_hint=option
        ) from None
    bad = [v for v in values if not (math.isfinite(v) and 0 <= v <= lx.MAX_RHO)]
    if bad or not values:
        raise typer.BadParameter(
            f"expected round trips / tick period in [0, {lx.MAX_RHO:g}], got {text!r}",
            param_hint=option,
        )
    return tuple(sorted(set(values)))


@app.command("latency")
def latency(
    out: Annotated[
        Path, typer.Option(help="Directory to write figures, results.csv and REPORT.md to.")
    ],
    runs: Annotated[int, typer.Option(min=1, help="Simulator repetitions per cell.")] = 10,
    robots: Annotated[int, typer.Option(min=1, help="Robots N.")] = 30,
    seed: Annotated[int, typer.Option(min=0, help="Repetition r uses seed + r.")] = 0,
    max_ticks: Annotated[int, typer.Option(min=1, help="Stop a run that has not cleared.")] = 3000,
    loads: Annotated[
        str, typer.Option(help="Initial loads per task, comma-separated integers >= 0.")
    ] = "100,200,300,400",
    levels: Annotated[
        str,
        typer.Option(help=f"Round trip / tick period rho, each in [0, {lx.MAX_RHO:g}]."),
    ] = ",".join(f"{v:g}" for v in lx.LEVELS),
    tick_ms: Annotated[
        float,
        typer.Option(
            min=1.0, max=1000.0, help="Emulated tick period T (ms); delay rho T / 2 each way."
        ),
    ] = 20.0,
    algorithms: Annotated[
        str, typer.Option(help="Policies to compare (any registered).")
    ] = "threshold,automata",
    selections: Annotated[str, typer.Option(help="Subset of max,random.")] = "max,random",
    emulate: Annotated[
        bool,
        typer.Option(
            "--emulate",
            help="Also run the levels asynchronously in the process emulator and read their "
            "staleness back.",
        ),
    ] = False,
    emulate_levels: Annotated[
        str | None,
        typer.Option(help="With --emulate: the levels to emulate (default: all of --levels)."),
    ] = None,
    emulate_runs: Annotated[
        int, typer.Option(min=1, help="With --emulate: emulated repetitions per cell.")
    ] = 1,
) -> None:
    """Makespan against round trip / tick period: the simulator's lag model (obs_lag + act_lag =
    rho to the nearest tick) and, with --emulate, asynchronous emulation with that delay."""
    rhos = _levels(levels, "'--levels'")
    emulated: tuple[float, ...] = ()
    if emulate:
        emulated = rhos if emulate_levels is None else _levels(emulate_levels, "'--emulate-levels'")
        if not set(emulated) <= set(rhos):
            raise typer.BadParameter(
                f"expected some of --levels {levels!r}, got {emulate_levels!r}",
                param_hint="'--emulate-levels'",
            )
    elif emulate_levels is not None:
        raise typer.BadParameter("needs --emulate", param_hint="'--emulate-levels'")
    plan = lx.LatencyPlan(
        algorithms=_policies(algorithms),
        selections=_names(selections, lx.SELECTIONS, "'--selections'"),
        levels=rhos,
        robots=robots,
        runs=runs,
        seed=seed,
        max_ticks=max_ticks,
        loads=parse_loads(loads),
        tick_ms=tick_ms,
        emulate_levels=emulated,
        emulate_runs=emulate_runs,
    )
    make_out(out)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from swarm.orchestrator.experiments import latency_report as lr

    started = time.perf_counter()
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn())
    with Progress(*columns, console=Console(stderr=True)) as bar:
        task = bar.add_task("simulating", total=len(plan.cells()))

        def progress(what: str, done: int) -> None:
            bar.update(task, advance=done, description=what or "simulating")

        results, sims = lx.simulate_latency(plan, progress)
        if emulate:
            lx.emulate_latency(plan, results, sims, out / "logs", progress)
    wall_s = time.perf_counter() - started
    rows = [lx.row(r, sims) for r in results]
    lr.write_csv(rows, out / "results.csv")
    figures = lr.write_figures(rows, out, f"{robots} robots, {runs} runs, T {tick_ms:g} ms")
    header = {
        "command": "swarm " + shlex.join(sys.argv[1:]),
        "robots": robots,
        "loads": list(plan.loads),
        "runs": runs,
        "seed": seed,
        "tick_ms": tick_ms,
        "emulate_runs": emulate_runs if emulate else 0,
        "wall_s": wall_s,
    }
    errors = [f"{r.cell.line} rho {r.cell.level:g}: {e.error}" for r in results
              for e in r.emulated if e.error]  # fmt: skip
    header["errors"] = errors
    (out / "REPORT.md").write_text(lr.report(rows, header, figures))
    print(json.dumps({"out": str(out), "wall_s": wall_s, "cells": len(rows),
                      "emulated": sum(len(r.emulated) for r in results),
                      "errors": errors}))  # fmt: skip
    if errors:
        print(f"swarm: error: {len(errors)} emulated runs failed: {errors[0]}", file=sys.stderr)
        raise typer.Exit(1)
