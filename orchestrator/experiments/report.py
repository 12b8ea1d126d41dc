"""REPORT.md of `swarm experiment paper`: the run, the claims table, each claim's evidence,
every configuration and the figures. Pure: outcomes and claims in, Markdown out."""

from __future__ import annotations

from collections.abc import Sequence

from swarm.orchestrator.experiments.claims import Claim
from swarm.orchestrator.experiments.paper import NAMES, Outcome
from swarm.orchestrator.experiments.results import row


def _table(columns: Sequence[str], rows: Sequence[Sequence]) -> str:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]
    return "\n".join(lines)


def claims_table(claims: Sequence[Claim]) -> str:
    return _table(
        ("#", "the paper's claim", "measure", "effect [95% CI]", "verdict"),
        [(c.number, c.text, c.measure, c.effect, f"**{c.verdict}**") for c in claims],
    )


def _fmt(x, digits=1) -> str:
    if x is None:
        return "-"
    return f"{x:.{digits}f}" if isinstance(x, float) else str(x)


def report(outcomes: Sequence[Outcome], claims: Sequence[Claim], header: dict, figures) -> str:
    """REPORT.md: the run, the claims table, each claim's evidence, every configuration, figures."""
    uncleared = sum(int((~o.cleared).sum()) for o in outcomes)
    total = sum(o.cleared.size for o in outcomes)
    parts = [
        "# The paper's experiments, reproduced",
        "",
        f"Command: `{header['command']}`  ",
        f"Backend: {header['backend']}; {header['robots']} robots; loads {header['loads']}; "
        f"{header['runs']} runs per configuration (seeds {header['seed']}..{header['seed'] + header['runs'] - 1}, "
        f"shared by every configuration); max {header['max_ticks']} ticks; "
        f"{len(outcomes)} configurations; {header['wall_s']:.1f} s to run them.",
        "",
        "Makespan: ticks until all load is done and no arrival can come. Effects are differences "
        "of mean makespans with 95% Welch (Satterthwaite) intervals; 'significant' means the "
        "interval excludes 0. Dynamic mode: Poisson arrivals with lambda(t) = max(0, lambda0 - t) "
        "per task on top of the same initial loads. Every configuration uses the same seeds, so "
        "its runs are paired with the other configurations' (common random numbers); the Welch "
        "intervals ignore that pairing and are, if anything, conservative.",
        "",
    ]
    if uncleared:
        parts += [
            f"**{uncleared} of {total} runs did not clear within {header['max_ticks']} ticks**; their "
            "makespan counts as the ticks run (a lower bound), so effects involving them are "
            "understated. Raise `--max-ticks` to see them finish.",
            "",
        ]
    parts += ["## The claims", "", claims_table(claims), ""]
    for c in claims:
        parts += [f"### Claim {c.number}: {c.text}", "", f"**{c.verdict}.** {c.finding}", ""]
        if c.rows:
            parts += [_table(c.columns, c.rows), ""]
    cols = (
        "algorithm",
        "rule",
        "noise",
        "mode",
        "runs",
        "cleared",
        "makespan mean ± std",
        "95% CI",
        "optimum",
        "ratio",
        "work",
        "wasted",
        "idle",
        "switches/robot",
    )
    rows = []
    for o in outcomes:
        r = row(o)
        mode = "static" if r["mode"] == "static" else f"dyn {r['lambda0']:g}"
        rows.append(
            (
                NAMES[r["algorithm"]],
                r["selection"],
                f"{r['noise']:g}",
                mode,
                r["runs"],
                f"{r['cleared']:.0%}",
                f"{r['makespan_mean']:.1f} ± {r['makespan_std']:.1f}",
                f"[{r['makespan_ci95_lo']:.1f}, {r['makespan_ci95_hi']:.1f}]",
                _fmt(r["optimum"]),
                _fmt(r["ratio"], 2),
                f"{r['work']:.0f}",
                f"{r['wasted']:.0f}",
                f"{r['idle']:.0f}",
                f"{r['switches']:.2f}",
            )
        )
    parts += ["## Every configuration", "", "(also in `results.csv`)", "", _table(cols, rows), ""]
    if figures:
        parts += ["## Figures", ""]
        parts += [f"![{p.stem}]({p.name})" for p in figures]
        parts += [""]
    return "\n".join(parts)
