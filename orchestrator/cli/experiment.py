"""`swarm experiment paper`: the paper's grid of experiments, figures, results.csv and REPORT.md."""

from __future__ import annotations

import json
import shlex
import sys
import time
from pathlib import Path
from typing import Annotated

import typer

from swarm.orchestrator.cli import fault_options as f
from swarm.orchestrator.experiments import paper as ex
from swarm.orchestrator.experiments import results

app = typer.Typer(help="Reproduce published experiments.", no_args_is_help=True)


def _floats(text: str, option: str) -> tuple[float, ...]:
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise typer.BadParameter(
            f"expected comma-separated numbers, got {text!r}", param_hint=option
        ) from None
    if any(v < 0 for v in values):
        raise typer.BadParameter(f"expected numbers >= 0, got {text!r}", param_hint=option)
    return values


def make_out(out: Path) -> None:
    """The experiment's output directory, made if need be; a usage error naming --out if not."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise typer.BadParameter(
            f"cannot create {out}: {err.strerror}", param_hint="'--out'"
        ) from None


def _names(text: str, allowed: tuple[str, ...], option: str) -> tuple[str, ...]:
    values = tuple(x.strip() for x in text.split(",") if x.strip())
    bad = [v for v in values if v not in allowed]
    if bad or not values:
        raise typer.BadParameter(
            f"expected some of {','.join(allowed)}, got {text!r}", param_hint=option
        )
    return values


def _policies(text: str) -> tuple[str, ...]:
    from swarm.robot.errors import PolicyLoadError
    from swarm.robot.registry import REGISTRY

    values = tuple(dict.fromkeys(x.strip() for x in text.split(",") if x.strip()))
    if not values:
        raise typer.BadParameter(
            "expected some policies, e.g. threshold,automata,lrp", param_hint="'--algorithms'"
        )
    for name in values:
        try:
            REGISTRY.get(name)
        except PolicyLoadError as err:
            raise typer.BadParameter(str(err), param_hint="'--algorithms'") from None
    return values


@app.command("paper")
def paper(
    out: Annotated[
        Path, typer.Option(help="Directory to write figures, results.csv and REPORT.md to.")
    ],
    runs: Annotated[int, typer.Option(min=1, help="Repetitions per configuration.")] = 10,
    robots: Annotated[int, typer.Option(min=1, help="Robots N.")] = 30,
    seed: Annotated[int, typer.Option(min=0, help="Repetition r uses seed + r.")] = 0,
    max_ticks: Annotated[
        int, typer.Option(min=1, help="Stop a run that has not cleared.")
    ] = 10_000,
    emulate: Annotated[
        bool,
        typer.Option("--emulate", help="Run every repetition in the process emulator (lockstep)."),
    ] = False,
    algorithms: Annotated[
        str,
        typer.Option(
            help="Policies, comma-separated: the paper's threshold,automata, or any registered "
            "one ('swarm policy list') or package.module:Name."
        ),
    ] = "threshold,automata",
    selections: Annotated[str, typer.Option(help="Subset of max,random.")] = "max,random",
    noises: Annotated[
        str, typer.Option(help="Noise levels (std of S, eq. 11).")
    ] = "0,0.005,0.05,0.2",
    lambdas: Annotated[
        str, typer.Option(help="Dynamic modes: lambda0 values (alpha 1); '' for none.")
    ] = "10,20",
    static: Annotated[
        bool, typer.Option("--static/--no-static", help="Include static loads.")
    ] = True,
    loss: f.LossOpt = None,
    burst: f.BurstOpt = None,
    partition: f.PartitionOpt = None,
    crash: f.CrashOpt = None,
    restart: f.RestartOpt = None,
    faults_file: f.FaultsFileOpt = None,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print the claims as one JSON object.")
    ] = False,
) -> None:
    """The paper's experiments: RTM and LA, max and random, noise levels, static and dynamic
    loads; under a fault schedule too (the same options as swarm sim and swarm up)."""
    model, _ = f.build_faults(**f.fault_options(locals()))
    plan = ex.Plan(
        faults=model,
        algorithms=_policies(algorithms),
        selections=_names(selections, ex.SELECTIONS, "'--selections'"),
        noises=_floats(noises, "'--noises'"),
        lambdas=tuple(v for v in _floats(lambdas, "'--lambdas'") if v > 0),
        static=static,
        robots=robots,
        runs=runs,
        seed=seed,
        max_ticks=max_ticks,
    )
    if not plan.settings():
        raise typer.BadParameter(
            "the grid is empty: give --static or some --lambdas", param_hint="'--lambdas'"
        )
    make_out(out)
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
    label = f"{robots} robots, {runs} runs" + (", emulated" if emulate else "")
    figures = results.write_figures(outcomes, out, label)
    results.write_csv(outcomes, out / "results.csv")
    found = cl.evaluate(outcomes, max_ticks)
    header = {
        "command": "swarm " + shlex.join(sys.argv[1:])
        if sys.argv[1:2] == ["experiment"]
        else "swarm experiment paper",
        "backend": "process emulator, lockstep (one OS process per robot)"
        if emulate
        else "batch simulator",
        "robots": robots,
        "loads": list(plan.loads),
        "runs": runs,
        "seed": seed,
        "max_ticks": max_ticks,
        "wall_s": wall_s,
    }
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
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
    )
    backend = "emulating" if emulate else "simulating"
    with Progress(*columns, console=Console(stderr=True), transient=False) as bar:
        task = bar.add_task(backend, total=len(plan.settings()))

        def progress(what: str, done: int) -> None:
            bar.update(task, advance=done, description=f"{backend} {what}" if what else backend)

        if emulate:
            return ex.emulate_plan(plan, out / "logs", progress)
        return ex.simulate_plan(plan, progress)
