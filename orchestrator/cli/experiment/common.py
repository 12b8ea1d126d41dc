"""What the experiment commands share: their option groups, the parsing of their lists, the
output directory, one progress bar and one report header."""

from __future__ import annotations

import shlex
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from swarm.environment.model.world import WorldParams

SHORT_MAX_TICKS = 3000  # the robustness and latency grids: a run that has not cleared by then
Progress = Callable[[str, int], None]  # (what is running, settings done) of a grid

MaxTicksOpt = Annotated[int, typer.Option(min=1, help="Stop a run that has not cleared.")]
AlgorithmsOpt = Annotated[str, typer.Option(help="Policies to compare (any registered).")]
LambdasOpt = Annotated[
    str, typer.Option(help="Dynamic modes: lambda0 values (alpha 1); '' for none.")
]


@dataclass(frozen=True)
class Grid:
    """Where an experiment writes, and the repetitions of every cell of its grid."""

    out: Annotated[
        Path, typer.Option(help="Directory to write figures, results.csv and REPORT.md to.")
    ]
    runs: Annotated[int, typer.Option(min=1, help="Repetitions per cell.")] = 10
    robots: Annotated[int, typer.Option(min=1, help="Robots N.")] = 30
    seed: Annotated[int, typer.Option(min=0, help="Repetition r uses seed + r.")] = 0
    max_ticks: MaxTicksOpt = WorldParams.max_ticks

    def make_out(self) -> Path:
        """The output directory, made if need be; a usage error naming --out if not."""
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise typer.BadParameter(
                f"cannot create {self.out}: {err.strerror}", param_hint="'--out'"
            ) from None
        return self.out

    def header(self, experiment: str, loads: Sequence[int], wall_s: float, **more) -> dict:
        """The head of REPORT.md: the command that ran, the grid, the wall time, and ``more``."""
        given = sys.argv[1:2] == ["experiment"]  # not when called in-process (a test)
        command = "swarm " + shlex.join(sys.argv[1:]) if given else f"swarm experiment {experiment}"
        return {
            "command": command,
            "robots": self.robots,
            "loads": list(loads),
            "runs": self.runs,
            "seed": self.seed,
            "max_ticks": self.max_ticks,
            "wall_s": wall_s,
            **more,
        }


@dataclass(frozen=True)
class Policies:
    """The policies and the selection rules an experiment compares."""

    algorithms: AlgorithmsOpt = "threshold,automata"
    selections: Annotated[str, typer.Option(help="Subset of max,random.")] = "max,random"

    def names(self) -> tuple[str, ...]:
        return policies(self.algorithms)

    def rules(self, allowed: tuple[str, ...]) -> tuple[str, ...]:
        return names(self.selections, allowed, "'--selections'")


@dataclass(frozen=True)
class LoadModes:
    """Static loads, dynamic ones (a Poisson rate lambda0 decaying by 1 a tick), or both."""

    lambdas: LambdasOpt = "10"
    static: Annotated[bool, typer.Option("--static/--no-static", help="Include static loads.")] = (
        True
    )

    def rates(self) -> tuple[float, ...]:
        return tuple(v for v in numbers(self.lambdas, "'--lambdas'") if v > 0)


def numbers(text: str, option: str) -> tuple[float, ...]:
    """Comma-separated numbers >= 0; a usage error names ``option``."""
    try:
        values = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise typer.BadParameter(
            f"expected comma-separated numbers, got {text!r}", param_hint=option
        ) from None
    if any(v < 0 for v in values):
        raise typer.BadParameter(f"expected numbers >= 0, got {text!r}", param_hint=option)
    return values


def names(text: str, allowed: tuple[str, ...], option: str) -> tuple[str, ...]:
    """Some of ``allowed``, comma-separated; a usage error names ``option``."""
    values = tuple(x.strip() for x in text.split(",") if x.strip())
    bad = [v for v in values if v not in allowed]
    if bad or not values:
        raise typer.BadParameter(
            f"expected some of {','.join(allowed)}, got {text!r}", param_hint=option
        )
    return values


def policies(text: str) -> tuple[str, ...]:
    """Registered policies (or package.module:Name), comma-separated, each once."""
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


@contextmanager
def progress_bar(
    total: int, label: str = "simulating", *, prefix: bool = False, clock: bool = False
) -> Iterator[Progress]:
    """A bar on stderr over ``total`` settings, and the callback that moves it: its text is
    what is running (after ``label`` with ``prefix``), else ``label``; ``clock`` adds the
    time elapsed."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
    from rich.progress import Progress as Bar

    columns = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn()]
    if clock:
        columns.append(TimeElapsedColumn())
    with Bar(*columns, console=Console(stderr=True), transient=False) as bar:
        task = bar.add_task(label, total=total)

        def progress(what: str, done: int) -> None:
            text = (f"{label} {what}" if prefix else what) if what else label
            bar.update(task, advance=done, description=text)

        yield progress
