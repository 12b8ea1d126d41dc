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

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarm.environment.model.faults import Crash, FaultModel, Partition
from swarm.environment.model.world import WorldParams
from swarm.orchestrator.config import RunConfig
from swarm.orchestrator.experiments.host_check import Verdict, judge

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
    host: Verdict | None = None  # the async run's (host_check): not kept up, left out

    @property
    def ratio(self) -> np.ndarray:
        return self.makespan / self.optimum

    @property
    def ratio_faults(self) -> np.ndarray:
        return self.makespan / self.aware


Progress = Callable[[str, int], None]


def simulate_faults(plan: FaultPlan, progress: Progress | None = None) -> list[Result]:
    """Every cell in the batch simulator: per policy, every load mode, fault level and
    repetition, and both oracles, in one :func:`simulate_many` (a batch per algorithm: the
    per-tick cost is paid once for all the cells, and the runs that never clear share
    their tail instead of stepping one each)."""
    from swarm.orchestrator.sim import simulate_many

    results = []
    by_policy: dict[tuple, list[Cell]] = {}
    for cell in plan.cells():
        by_policy.setdefault((cell.algorithm, cell.selection), []).append(cell)
    for cells in by_policy.values():
        if progress:
            progress(cells[0].line, 0)
        cfgs = [plan.config(c, r) for c in cells for r in range(plan.runs)]
        clean = [c.with_(algorithm="oracle", faults=FaultModel()) for c in cfgs]
        aware = [c.with_(algorithm="oracle") for c in cfgs]
        every = simulate_many(cfgs + clean + aware)
        n = len(cfgs)
        ours, best, fair = every[:n], every[n : 2 * n], every[2 * n :]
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
                if mode == "async":  # the machine's verdict; once more, slower, if it lagged
                    summary, result.host = judge(_alone(cfg, name, path), emu, summary)
                    if not result.host.counts or summary.get("error"):
                        continue  # the machine's numbers, not the model's: left out
                if summary.get("ratio_faults") is not None:
                    result.emulated[mode] = summary["ratio_faults"]
                if mode == "lockstep":
                    differences += [f"{name}: {d}" for d in trace_differences(path, cfg, limit=3)]
    return differences


def _alone(cfg: RunConfig, name: str, path: Path):
    """A cell's async run made again, alone (host_check.judge's retry)."""

    def run(emu) -> dict:
        from swarm.orchestrator.emulate.run import run_standing

        path.unlink(missing_ok=True)
        made = run_standing([cfg], emu, run_id=name, host="127.0.0.1", port=0,
                            spawn=cfg.robots, log_paths=[path], live=False)  # fmt: skip
        return made[0] if made else {"error": "not made"}

    return run
