"""`swarm experiment faults`: robustness curves under the fault model both backends share.

One fault kind varies at a time, the others at none: i.i.d. loss, the mean
length of loss bursts (at loss 0.2), the fraction of robots crashed at tick 10
(without and with a restart 10 ticks later) and the length of a partition of 30%
of the robots from tick 5. Every cell is run ``runs`` times in the simulator
(repetition r: seed + r); each makespan is reported against the fault-free
optimum and against the fault-aware one (the oracle with the same workforce each
tick), whose ratio is the allocation's own efficiency. ``--emulate`` runs one
level of each kind again in the process emulator, in lockstep (checked equal to
the simulator) and asynchronously (where only the emulator can go).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarm.environment.model.faults import Crash, FaultModel, Partition
from swarm.environment.model.world import WorldParams
from swarm.orchestrator.config import RunConfig
from swarm.orchestrator.stats import summarize

KINDS = {  # kind -> (levels, the x axis label)
    "loss": ((0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5), "loss probability per message"),
    "burst": ((1.0, 5.0, 20.0), "mean loss burst (ticks), at loss 0.2"),
    "crash": ((0.0, 0.1, 0.2, 0.3, 0.4, 0.5), "fraction of robots crashed at tick 10"),
    "restart": ((0.0, 0.1, 0.2, 0.3, 0.4, 0.5), "fraction crashed at tick 10, back at 20"),
    "partition": ((0.0, 10.0, 20.0, 40.0, 80.0), "ticks 30% of robots are cut off, from 5"),
}
THRESHOLD = 1.5  # the robustness table: the first level past this ratio to the fault-aware optimum
EMULATED = {"loss": 0.2, "burst": 5.0, "crash": 0.3, "restart": 0.3, "partition": 20.0}


def fault_model(kind: str, level: float, robots: int) -> FaultModel:
    if kind == "loss":
        return FaultModel(loss=level)
    if kind == "burst":
        return FaultModel(loss=0.2, burst=level)
    if kind in ("crash", "restart"):
        count = round(level * robots)
        if count == 0:
            return FaultModel()
        back = 10 if kind == "restart" else None
        return FaultModel(crashes=(Crash(count, 10, back),))
    if kind == "partition":
        if level <= 0:
            return FaultModel()
        return FaultModel(partitions=(Partition(5, 5 + int(level), fraction=0.3),))
    raise ValueError(f"unknown fault kind {kind!r}: one of {', '.join(KINDS)}")


@dataclass(frozen=True, order=True)
class Cell:
    algorithm: str
    selection: str
    lambda0: float  # 0: static loads
    kind: str
    level: float

    @property
    def mode(self) -> str:
        return f"dynamic λ0 {self.lambda0:g}" if self.lambda0 > 0 else "static"

    @property
    def line(self) -> str:
        return f"{self.algorithm}/{self.selection}"


@dataclass(frozen=True)
class FaultPlan:
    algorithms: tuple[str, ...] = ("threshold", "automata")
    selections: tuple[str, ...] = ("max", "random")
    lambdas: tuple[float, ...] = (10.0,)
    static: bool = True
    kinds: tuple[str, ...] = tuple(KINDS)
    robots: int = 30
    runs: int = 10
    seed: int = 0
    max_ticks: int = 3000
    loads: tuple[int, ...] = (100, 200, 300, 400)

    def cells(self) -> list[Cell]:
        modes = ((0.0,) if self.static else ()) + tuple(self.lambdas)
        return [
            Cell(a, s, lam, kind, level)
            for a in self.algorithms
            for s in self.selections
            for lam in modes
            for kind in self.kinds
            for level in KINDS[kind][0]
        ]

    def config(self, cell: Cell, repetition: int) -> RunConfig:
        arrivals = (cell.lambda0,) if cell.lambda0 > 0 else None
        world = WorldParams(loads=self.loads, arrivals=arrivals, max_ticks=self.max_ticks)
        return RunConfig.of(
            cell.algorithm,
            {"selection": cell.selection},
            world=world,
            robots=self.robots,
            runs=1,
            seed=self.seed + repetition,
            faults=fault_model(cell.kind, cell.level, self.robots),
        )


@dataclass
class Result:
    cell: Cell
    makespan: np.ndarray  # (R,)
    cleared: np.ndarray
    optimum: np.ndarray  # the fault-free oracle's, per run
    aware: np.ndarray  # the fault-aware oracle's, per run
    emulated: dict = field(default_factory=dict)  # "lockstep"/"async" -> ratio to the aware one

    @property
    def ratio(self) -> np.ndarray:
        return self.makespan / self.optimum

    @property
    def ratio_faults(self) -> np.ndarray:
        return self.makespan / self.aware


Progress = Callable[[str, int], None]


def simulate_faults(plan: FaultPlan, progress: Progress | None = None) -> list[Result]:
    """Every cell in the batch simulator (its repetitions and both oracles in one batch)."""
    from swarm.orchestrator.sim import simulate_many

    results = []
    by_line: dict[tuple, list[Cell]] = {}
    for cell in plan.cells():
        by_line.setdefault((cell.algorithm, cell.selection, cell.lambda0), []).append(cell)
    for cells in by_line.values():
        if progress:
            progress(f"{cells[0].line}, {cells[0].mode}", 0)
        cfgs = [plan.config(c, r) for c in cells for r in range(plan.runs)]
        clean = [c.with_(algorithm="oracle", faults=FaultModel()) for c in cfgs]
        aware = [c.with_(algorithm="oracle") for c in cfgs]
        ours, best, fair = (simulate_many(x) for x in (cfgs, clean, aware))
        for i, cell in enumerate(cells):
            mine = slice(i * plan.runs, (i + 1) * plan.runs)

            def col(rs, name, mine=mine):
                return np.concatenate([getattr(r, name) for r in rs[mine]]).astype(float)

            results.append(
                Result(
                    cell,
                    col(ours, "makespan"),
                    col(ours, "cleared").astype(bool),
                    col(best, "makespan"),
                    col(fair, "makespan"),
                )
            )
        if progress:
            progress("", len(cells))
    return results


def emulate_subset(
    plan: FaultPlan, results: list[Result], log_dir: Path, progress: Progress | None = None
) -> list[str]:
    """One level of each kind (EMULATED), repetition 0, in the emulator: lockstep, checked
    against the simulator, and asynchronous. Returns the differences found (none: equal).

    One standing swarm per mode makes every run without crashes; a crash schedule's run has
    a fresh swarm of its own (crashed processes cannot be reset for the next run)."""
    from swarm.environment.hub.emulation import Emulation
    from swarm.orchestrator.analysis.traces import trace_differences
    from swarm.orchestrator.emulate.run import run_standing

    log_dir.mkdir(parents=True, exist_ok=True)
    differences = []
    swarms: dict[tuple[str, bool], list] = {}
    for result in results:
        cell = result.cell
        if EMULATED.get(cell.kind) != cell.level:
            continue
        cfg = plan.config(cell, 0)
        for mode in ("lockstep", "async"):
            name = f"{cell.algorithm}-{cell.selection}-{cell.kind}-{cell.lambda0:g}-{mode}"
            path = log_dir / f"{name}.mcap"
            path.unlink(missing_ok=True)
            crashes = cfg.faults is not None and bool(cfg.faults.crashes)
            swarms.setdefault((mode, crashes), []).append((result, cfg, name, path))
    for (mode, crashes), jobs in swarms.items():
        emu = Emulation(lockstep=mode == "lockstep")
        for batch in [[job] for job in jobs] if crashes else [jobs]:
            if progress:
                progress(
                    f"emulating {batch[0][2]}"
                    + (f" and {len(batch) - 1} more" if len(batch) > 1 else ""),
                    0,
                )
            summaries = run_standing(
                [cfg for _, cfg, _, _ in batch],
                emu,
                run_id=batch[0][2],
                host="127.0.0.1",
                port=0,
                spawn=batch[0][1].robots,
                log_paths=[path for *_, path in batch],
                live=False,
            )
            for k, (result, cfg, name, path) in enumerate(batch):
                summary = summaries[k] if k < len(summaries) else {"error": "not made"}
                if summary.get("error"):
                    differences.append(f"{name}: {summary['error']}")
                    continue
                if summary.get("ratio_faults") is not None:
                    result.emulated[mode] = summary["ratio_faults"]
                if mode == "lockstep":
                    differences += [f"{name}: {d}" for d in trace_differences(path, cfg, limit=3)]
    return differences


COLUMNS = (
    "algorithm", "selection", "mode", "kind", "level", "runs", "cleared",
    "makespan_mean", "makespan_ci95_lo", "makespan_ci95_hi", "optimum", "optimum_faults",
    "ratio", "ratio_faults", "ratio_faults_ci95_lo", "ratio_faults_ci95_hi",
    "emulated_lockstep", "emulated_async",
)  # fmt: skip


def row(r: Result) -> dict:
    m, q = summarize(r.makespan), summarize(r.ratio_faults)
    c = r.cell
    return {
        "algorithm": c.algorithm,
        "selection": c.selection,
        "mode": c.mode,
        "kind": c.kind,
        "level": c.level,
        "runs": len(r.makespan),
        "cleared": float(r.cleared.mean()),
        "makespan_mean": m["mean"],
        "makespan_ci95_lo": m["ci95"][0],
        "makespan_ci95_hi": m["ci95"][1],
        "optimum": float(r.optimum.mean()),
        "optimum_faults": float(r.aware.mean()),
        "ratio": float(r.ratio.mean()),
        "ratio_faults": q["mean"],
        "ratio_faults_ci95_lo": q["ci95"][0],
        "ratio_faults_ci95_hi": q["ci95"][1],
        "emulated_lockstep": r.emulated.get("lockstep"),
        "emulated_async": r.emulated.get("async"),
    }


def write_csv(results: Sequence[Result], path: Path) -> Path:
    from swarm.orchestrator.experiments.results import write_rows

    return write_rows((row(r) for r in results), COLUMNS, path)


def robustness(results: Sequence[Result]) -> list[dict]:
    """For each line, mode and kind: the first level whose ratio to the fault-aware optimum
    is past THRESHOLD, with its 95% interval (None: never, at the levels tried)."""
    groups: dict[tuple, list[Result]] = {}
    for r in results:
        groups.setdefault((r.cell.line, r.cell.mode, r.cell.kind), []).append(r)
    table = []
    for (line, mode, kind), rs in sorted(groups.items()):
        first = None
        for r in sorted(rs, key=lambda r: r.cell.level):
            s = summarize(r.ratio_faults)
            if s["mean"] is not None and s["mean"] > THRESHOLD:
                first = {"level": r.cell.level, "ratio": s["mean"], "ci95": s["ci95"]}
                break
        table.append({"line": line, "mode": mode, "kind": kind, "first": first})
    return table


def write_figures(results: Sequence[Result], out_dir: Path, label: str) -> list[Path]:
    """One figure per load mode: a panel per fault kind, a line per algorithm/rule (the
    ratio to the fault-aware optimum, mean and 95% band; dotted, the ratio to the
    fault-free one), emulated runs as markers."""
    from swarm.orchestrator.analysis.plots import _pyplot, _save, _wrap

    plt = _pyplot()
    written = []
    for mode in sorted({r.cell.mode for r in results}):
        mine = [r for r in results if r.cell.mode == mode]
        kinds = [k for k in KINDS if any(r.cell.kind == k for r in mine)]
        fig, axes = plt.subplots(1, len(kinds), figsize=(3.4 * len(kinds), 3.9), squeeze=False)
        fig.subplots_adjust(left=0.06, right=0.99, top=0.78, bottom=0.3, wspace=0.32)
        lines = sorted({r.cell.line for r in mine})
        for ax, kind in zip(axes[0], kinds, strict=True):
            for i, line in enumerate(lines):
                rs = sorted((r for r in mine if r.cell.kind == kind and r.cell.line == line),
                            key=lambda r: r.cell.level)  # fmt: skip
                x = [r.cell.level for r in rs]
                stats = [summarize(r.ratio_faults) for r in rs]
                mean = [s["mean"] for s in stats]
                colour = f"C{i}"
                ax.plot(x, mean, marker="o", ms=3, color=colour, label=line)
                ax.fill_between(x, [s["ci95"][0] for s in stats], [s["ci95"][1] for s in stats],
                                color=colour, alpha=0.18, lw=0)  # fmt: skip
                plain = [float(r.ratio.mean()) for r in rs]  # what the faults took, too
                ax.plot(x, plain, ls=":", lw=1.1, color=colour)
                for r in rs:
                    for how, marker in (("lockstep", "s"), ("async", "^")):
                        if how in r.emulated:
                            ax.plot([r.cell.level], [r.emulated[how]], marker, color=colour,
                                    mfc="none", ms=7)  # fmt: skip
            ax.axhline(THRESHOLD, color="grey", lw=0.8, ls="--")
            ax.set_title(kind, fontsize=10)
            ax.set_xlabel(_wrap(KINDS[kind][1], 3.0, 8), fontsize=8)
            ax.set_yscale("log")
            ax.grid(True, alpha=0.3)
        axes[0][0].set_ylabel(
            "makespan / optimum (solid: fault-aware, dotted: fault-free)", fontsize=8
        )
        handles, names = axes[0][0].get_legend_handles_labels()
        fig.legend(handles, names, loc="lower center", ncol=len(names), fontsize=8, frameon=False)
        title = f"Robustness, {mode} loads: {label}; squares lockstep, triangles async"
        fig.suptitle(_wrap(title, 3.4 * len(kinds) - 0.4, 10), fontsize=10)
        safe = mode.replace(" ", "-").replace("λ0", "lambda")
        written.append(_save(fig, out_dir / f"faults-{safe}.png"))
    return written


def report(results: Sequence[Result], header: dict, figures: Sequence[Path]) -> str:
    lines = [
        "# Robustness to faults",
        "",
        f"Command: `{header['command']}`  ",
        f"Backend: {header['backend']}; {header['robots']} robots, loads {header['loads']}, "
        f"{header['runs']} repetitions per cell (seed {header['seed']} + r); wall time "
        f"{header['wall_s']:.1f} s.",
        "",
        "Each makespan is divided by the fault-aware optimum: the central oracle given the same "
        "workforce each tick (the live robots that work: reached, or holding a commitment), "
        "which it may direct at will, so no policy beats it. A ratio of "
        "1 means the decentralised allocation lost nothing beyond the capacity the faults took.",
        "",
        f"## Robustness: the first level past {THRESHOLD} x the fault-aware optimum",
        "",
        "| algorithm/rule | loads | fault | first level | ratio there [95% CI] |",
        "|---|---|---|---|---|",
    ]
    for t in robustness(results):
        f = t["first"]
        at = "never, up to the last level" if f is None else f"{f['level']:g}"
        if f is not None and f["level"] == 0:
            at = "0: already without faults"
        ratio = "-" if f is None else f"{f['ratio']:.2f} [{f['ci95'][0]:.2f}, {f['ci95'][1]:.2f}]"
        lines.append(f"| {t['line']} | {t['mode']} | {t['kind']} | {at} | {ratio} |")
    if header.get("differences") is not None:
        diffs = header["differences"]
        lines += ["", "## Emulated", ""]
        lines.append(
            "Lockstep emulation equals the simulator on every emulated cell."
            if not diffs
            else "Differences between lockstep emulation and the simulator:\n\n"
            + "\n".join(f"- {d}" for d in diffs)
        )
    lines += ["", "## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures]
    lines += ["", "The numbers behind every point: `results.csv`.", ""]
    return "\n".join(lines)
