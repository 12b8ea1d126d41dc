"""Human-readable summaries (rich tables) for the terminal."""

from __future__ import annotations

from pathlib import Path

from rich.console import Console
from rich.table import Table


def _fmt(x, digits=2) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def print_sim_summary(s: dict, out: Path | None = None) -> None:
    console = Console()
    mode = "dynamic" if s["dynamic"] else "static"
    title = (
        f"swarm sim: {s['algorithm']}/{s['selection']}, {s['robots']} robots, "
        f"{s['runs']} runs, {mode} loads {s['loads']}, noise {s['noise']}, seed {s['seed']}"
    )
    console.print(f"[bold]{title}[/bold]")
    table = Table(show_header=True, header_style="bold")
    table.add_column("measure")
    table.add_column("value", justify="right")
    m = s["makespan"]
    table.add_row("cleared", f"{s['cleared']:.0%} of runs")
    table.add_row("makespan mean ± std", f"{_fmt(m['mean'])} ± {_fmt(m['std'])} ticks")
    table.add_row("makespan 95% CI", f"[{_fmt(m['ci95'][0])}, {_fmt(m['ci95'][1])}]")
    table.add_row("makespan min / max", f"{_fmt(m['min'], 0)} / {_fmt(m['max'], 0)}")
    table.add_row("optimum (oracle)", f"{_fmt(s['optimum'])} ticks")
    table.add_row("ratio to optimum", _fmt(s["ratio"], 3))
    table.add_row("work robot-ticks", _fmt(s["work_ticks"], 1))
    table.add_row("wasted robot-ticks", _fmt(s["wasted_ticks"], 1))
    table.add_row("idle robot-ticks", _fmt(s["idle_ticks"], 1))
    table.add_row("switches per robot", _fmt(s["switches_per_robot"]))
    table.add_row("wall time", f"{s['wall_s']:.3f} s")
    console.print(table)
    if s["cleared"] < 1:
        console.print(
            "[yellow]Some runs hit --max-ticks without clearing; their makespan counts as "
            "max-ticks (a lower bound). Raise --max-ticks to see them finish.[/yellow]"
        )
    if out is not None:
        console.print(f"log written to {out}")
