"""Terminal tables (rich) for `swarm analyze`, `swarm compare` and `swarm experiment`."""

from __future__ import annotations

from pathlib import Path

from rich.console import Console
from rich.table import Table

from orchestrator.analysis import EMULATED_MEASURES, MEASURES


def _f(x, digits: int = 1) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def _name(run: dict) -> str:
    return Path(run["file"]).name + (" (torn)" if run["torn"] else "")


def _config(run: dict) -> str:
    mode = "dynamic" if run["dynamic"] else "static"
    return (
        f"{run['algorithm']}/{run['selection']}, {run['robots']} robots, loads {run['loads0']}, "
        f"noise {run['noise']:g}, {mode}"
    )


SHORT = {
    "cleared": "cleared",
    "makespan": "makespan",
    "optimum": "optimum",
    "ratio": "ratio",
    "work_ticks": "work",
    "wasted_ticks": "wasted",
    "idle_ticks": "idle",
    "switches_per_robot": "switches",
}


def _digits(key: str) -> int:
    return 3 if key == "ratio" else 2 if key in ("switches_per_robot", "staleness_ticks") else 1


def print_analysis(result: dict) -> None:
    console, runs, mean = Console(), result["runs"], result["mean"]
    emulated = any(r["source"] == "emulator" for r in runs)
    measures = MEASURES + (EMULATED_MEASURES if emulated else ())
    configs = sorted({_config(r) for r in runs})
    console.print(f"[bold]swarm analyze: {len(runs)} run(s)[/bold]; " + "; ".join(configs))
    if len(runs) > 1:
        table = Table(title="per run", header_style="bold")
        table.add_column("run")
        for key in SHORT.values():
            table.add_column(key, justify="right")
        for r in runs:
            table.add_row(_name(r), *[_f(r.get(k), _digits(k)) for k in SHORT])
        console.print(table)
    table = Table(
        title=f"over {len(runs)} runs" if len(runs) > 1 else _name(runs[0]), header_style="bold"
    )
    table.add_column("measure")
    if len(runs) > 1:
        for col in ("mean", "95% CI", "min", "max"):
            table.add_column(col, justify="right")
        for key, label, _ in measures:
            m = mean[key]
            digits = _digits(key)
            table.add_row(
                label,
                _f(m["mean"], digits),
                _interval(m, digits),
                _f(m["min"], digits),
                _f(m["max"], digits),
            )
    else:
        table.add_column("value", justify="right")
        for key, label, _ in measures:
            table.add_row(label, _f(runs[0].get(key), _digits(key)))
    console.print(table)
    _print_tasks(console, runs)
    if emulated:
        _print_messages(console, runs)
        _print_membership(console, runs)
    if any(not r["cleared"] for r in runs):
        console.print(
            "[yellow]Some runs did not clear; their makespan is the ticks they ran "
            "(a lower bound).[/yellow]"
        )
    if result.get("plot"):
        console.print(f"plot written to {result['plot']}")


def _print_membership(console: Console, runs: list[dict]) -> None:
    """One line per run: joins, rejoins, leaves, who left, and from which hosts."""
    from environment.membership import id_ranges

    for r in runs:
        m = r.get("membership")
        if not m:
            continue
        left = f"; left: robots {id_ranges(m['left'])}" if m["left"] else ""
        console.print(
            f"membership of {_name(r)}: {m['joins']} joins ({m['rejoins']} rejoins), "
            f"{m['leaves']} leaves{left}; from {', '.join(m['hosts'])}"
        )


def _interval(s: dict, digits: int = 2) -> str:
    lo, hi = s["ci95"]
    return "-" if lo is None else f"[{lo:.{digits}f}, {hi:.{digits}f}]"


def _print_tasks(console: Console, runs: list[dict]) -> None:
    kinds = {r["policy"]["kind"] for r in runs} - {None}
    value = {"thresholds": "mean threshold", "probabilities": "mean probability"}
    table = Table(title="per task: robots engaged and the final policies", header_style="bold")
    for col in (
        "run",
        "task",
        "robots on it: mean",
        "max",
        " / ".join(value[k] for k in sorted(kinds)) or "policy",
        "robots preferring it",
    ):
        table.add_column(col, justify="left" if col == "run" else "right")
    for r in runs:
        rp, pol = r["robots_per_task"], r["policy"]
        digits = 3 if pol["kind"] == "probabilities" else 1
        for j in range(len(r["loads0"])):
            table.add_row(
                _name(r) if j == 0 else "",
                str(j),
                _f(rp["mean"][j] if rp["mean"] else None, 2),
                _f(rp["max"][j] if rp["max"] else None),
                f"{pol['mean'][j]:.{digits}f}" if pol["kind"] else "-",
                str(pol["specialists"][j]) if pol["kind"] else "-",
            )
        table.add_section()
    table.caption = (
        "final policy: each robot's last logged state; a robot prefers the task of its lowest "
        "threshold (RTM) or highest probability (LA)"
    )
    console.print(table)


def _print_messages(console: Console, runs: list[dict]) -> None:
    keys = (
        "made",
        "sent",
        "in_time",
        "late",
        "dropped",
        "lost_obs",
        "lost_choices",
        "delayed",
        "rejected",
        "crashed",
    )
    heads = (
        "robot",
        "made",
        "sent",
        "in time",
        "late",
        "dropped",
        "lost obs",
        "lost choices",
        "delayed",
        "rejected",
        "crashed",
        "stale (ticks)",
        "delay (ms)",
    )

    def cells(c: dict, s: dict) -> list[str]:
        counts = [str(c.get(k, 0)) for k in keys]
        return [*counts, _f(s.get("ticks_mean"), 3), _f(s.get("delay_ms_mean"), 2)]

    for r in runs:
        if "messages" not in r:
            continue
        table = Table(title=f"messages: {_name(r)}", header_style="bold")
        for h in heads:
            table.add_column(h, justify="right")
        if len(runs) == 1:  # per robot for one run; totals only when there are several
            stale = r["staleness"]["per_robot"]
            for robot, counts in r["messages"]["per_robot"].items():
                table.add_row(robot, *cells(counts, stale.get(robot, {})))
            table.add_section()
        table.add_row("all", *cells(r["messages"]["total"], r["staleness"]))
        table.caption = (
            "made: choices decided; sent: made - lost before sending; staleness: counted tick - "
            "tick decided on; delay: injected obs + choice delay per counted choice"
        )
        console.print(table)


def print_comparison(result: dict) -> None:
    console = Console()
    table = Table(
        title=f"swarm compare: B - A  (A: {result['a']}, {result['n_a']} runs; B: {result['b']}, "
        f"{result['n_b']} runs)",
        header_style="bold",
    )
    for col in ("measure", "A mean", "B mean", "B - A", "95% CI (Welch)", "reading"):
        table.add_column(col, justify="left" if col in ("measure", "reading") else "right")
    for m in result["measures"]:
        lo, hi = m["ci95"]
        ci = "-" if lo is None else f"[{lo:+.2f}, {hi:+.2f}]"
        colour = {"better": "green", "worse": "red"}.get(m["reading"], "")
        reading = f"[{colour}]{m['reading']}[/{colour}]" if colour else m["reading"]
        table.add_row(
            m["label"], f"{m['a']:.2f}", f"{m['b']:.2f}", f"{m['difference']:+.2f}", ci, reading
        )
    console.print(table)


def print_claims(claims, out_dir: Path, wall_s: float) -> None:
    console = Console()
    table = Table(title="the paper's claims", header_style="bold", show_lines=True)
    for col in ("#", "claim", "effect [95% CI]", "verdict"):
        table.add_column(col)
    for c in claims:
        table.add_row(str(c.number), c.text, c.effect, c.verdict)
    console.print(table)
    console.print(f"wrote {out_dir}/REPORT.md, results.csv and figures in {wall_s:.1f} s")
