"""`swarm experiment paper`: the paper's grid of experiments, figures, results.csv and REPORT.md."""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from swarm.orchestrator.cli.experiment import common
from swarm.orchestrator.cli.fault_options import FaultOptions
from swarm.orchestrator.cli.groups import grouped
from swarm.orchestrator.experiments import paper as ex
from swarm.orchestrator.experiments import results


@dataclass(frozen=True)
class PaperGrid(common.Grid):
    runs: Annotated[int, typer.Option(min=1, help="Repetitions per configuration.")] = 10


@dataclass(frozen=True)
class PaperPolicies(common.Policies):
    algorithms: Annotated[
        str,
        typer.Option(
            help="Policies, comma-separated: the paper's threshold,automata, or any registered "
            "one ('swarm policy list') or package.module:Name."
        ),
    ] = "threshold,automata"


@dataclass(frozen=True)
class PaperModes(common.LoadModes):
    lambdas: common.LambdasOpt = "10,20"


@grouped
def paper(
    *,
    grid: PaperGrid,
    emulate: Annotated[
        bool,
        typer.Option("--emulate", help="Run every repetition in the process emulator (lockstep)."),
    ] = False,
    choices: PaperPolicies,
    noises: Annotated[
        str, typer.Option(help="Noise levels (std of S, eq. 11).")
    ] = "0,0.005,0.05,0.2",
    modes: PaperModes,
    faults: FaultOptions,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print the claims as one JSON object.")
    ] = False,
) -> None:
    """The paper's experiments: RTM and LA, max and random, noise levels, static and dynamic
    loads; under a fault schedule too (the same options as swarm sim and swarm up)."""
    model, _ = faults.build()
    plan = ex.Plan(
        faults=model,
        algorithms=choices.names(),
        selections=choices.rules(ex.SELECTIONS),
        noises=common.numbers(noises, "'--noises'"),
        lambdas=modes.rates(),
        static=modes.static,
        robots=grid.robots,
        runs=grid.runs,
        seed=grid.seed,
        max_ticks=grid.max_ticks,
    )
    if not plan.settings():
        raise typer.BadParameter(
            "the grid is empty: give --static or some --lambdas", param_hint="'--lambdas'"
        )
    out = grid.make_out()
    from swarm.orchestrator.cli.tables import print_claims
    from swarm.orchestrator.experiments import claims as cl
    from swarm.orchestrator.experiments.report import report

    started = time.perf_counter()
    try:
        outcomes = _run(plan, out, emulate)
    except ex.ExperimentError as err:
        print(f"swarm: error: {err}", file=sys.stderr)
        raise typer.Exit(1) from None
    wall_s = time.perf_counter() - started
    label = f"{grid.robots} robots, {grid.runs} runs" + (", emulated" if emulate else "")
    figures = results.write_figures(outcomes, out, label)
    results.write_csv(outcomes, out / "results.csv")
    found = cl.evaluate(outcomes, grid.max_ticks)
    backend = "batch simulator"
    if emulate:
        backend = "process emulator, lockstep (one OS process per robot)"
    header = grid.header("paper", plan.loads, wall_s, backend=backend)
    (out / "REPORT.md").write_text(report(outcomes, found, header, figures))
    (out / "plan.json").write_text(json.dumps(plan.to_dict(), indent=2))
    if json_out:
        print(
            json.dumps(
                {
                    "out": str(out),
                    "wall_s": wall_s,
                    "claims": [
                        {
                            "number": c.number,
                            "claim": c.text,
                            "measure": c.measure,
                            "effect": c.effect,
                            "verdict": c.verdict,
                            "finding": c.finding,
                        }
                        for c in found
                    ],
                }
            )
        )
    else:
        print_claims(found, out, wall_s)


def _run(plan: ex.Plan, out: Path, emulate: bool) -> list[ex.Outcome]:
    backend = "emulating" if emulate else "simulating"
    with common.progress_bar(len(plan.settings()), backend, prefix=True, clock=True) as progress:
        if emulate:
            return ex.emulate_plan(plan, out / "logs", progress)
        return ex.simulate_plan(plan, progress)
