"""`swarm experiment latency`: makespan against round trip / tick period, in the simulator's
lag model and in asynchronous emulation side by side.

The x axis is rho = round trip / tick period, in [0, MAX_RHO]. In asynchronous
emulation (``--tick-ms T``) each one-way delay is ``rho T / 2`` (no jitter), so
a choice decided on the observation sent at the start of tick t comes back
``rho T`` later, plus the processing time, and counts in tick
``t + floor(rho + processing / T)``. The simulator's lag model has whole ticks:
its work at tick t was decided on the observation of tick t - (L + A), and only
the sum L + A changes a run (the split moves when a robot decides, not what it
knows; ``tests/unit/test_latency.py``). The mapping (docs/model.md, "Latency"):
``L + A = lag_ticks(rho) = floor(rho + 1/2)``, rho to the nearest tick, halves
up (between floor(rho), no processing time, and ceil(rho), processing that
always crosses a tick boundary: the emulator measures a mean staleness in
between), split ``L = (L + A) // 2`` to the observation and the rest to the
choice.

Every cell (algorithm, rule, level) is simulated ``runs`` times (repetition r:
seed + r) at its mapped lags. ``--emulate`` runs ``emulate_runs`` repetitions
of some levels asynchronously, reads each log's work staleness back
(swarm.orchestrator.analysis.staleness) and compares the emulated makespan with the
simulator's 95% prediction interval at the mapped lags and at the *matched*
lags, the whole ticks nearest the staleness the emulated run measured.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarm.environment.model.timing import Timing
from swarm.environment.model.world import WorldParams
from swarm.orchestrator.config import RunConfig
from swarm.orchestrator.stats import summarize, t975

LEVELS = (0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0)
MAX_RHO = 5.0
SELECTIONS = ("max", "random")


def lag_ticks(rho: float) -> int:
    """The lag model's staleness L + A for a round trip of ``rho`` tick periods: rho to the
    nearest whole tick, halves up."""
    if not (isinstance(rho, int | float) and math.isfinite(rho) and 0 <= rho <= MAX_RHO):
        raise ValueError(f"rho must be a number in [0, {MAX_RHO:g}]: {rho!r}")
    return int(math.floor(rho + 0.5))


def split(ticks: int) -> tuple[int, int]:
    """(obs_lag, act_lag) with this sum: half (rounded down) to the observation."""
    return ticks // 2, ticks - ticks // 2


def lags(rho: float) -> tuple[int, int]:
    """(obs_lag, act_lag) of the simulator's lag model at ``rho``."""
    return split(lag_ticks(rho))


def one_way_ms(rho: float, tick_ms: float) -> float:
    """Each direction's delay in asynchronous emulation: half the round trip rho * T."""
    return rho * tick_ms / 2


def stalled_robots(choices: dict, robots: int, ticks: int, rho: float) -> int:
    """Robots of an emulated run that stopped deciding: no counted choice decided on any of the
    observations of its last 10 + 3 lag_ticks(rho) ticks (their work there is staler than any
    delay of rho explains). ``choices``: RunLog.choices."""
    from swarm.orchestrator.analysis.runlog import COUNTED

    since = ticks - 10 - 3 * lag_ticks(rho)
    if since <= 0:
        return 0
    newest = {r: max((c[0] for c in rows if c[2] in COUNTED), default=-1)
              for r, rows in choices.items()}  # fmt: skip
    return sum(newest.get(r, -1) < since for r in range(robots))


def prediction(values: np.ndarray, m: int = 1) -> tuple[float, float]:
    """The 95% interval of the mean of ``m`` new runs, from the sample ``values`` (Student t:
    mean +- t s sqrt(1/n + 1/m)); the sample's single value twice for n = 1."""
    x = np.asarray(values, dtype=np.float64)
    if x.size < 2:
        return float(x.mean()), float(x.mean())
    half = t975(x.size - 1) * float(x.std(ddof=1)) * math.sqrt(1 / x.size + 1 / m)
    return float(x.mean()) - half, float(x.mean()) + half


@dataclass(frozen=True, order=True)
class Cell:
    algorithm: str
    selection: str
    level: float  # rho

    @property
    def line(self) -> str:
        return f"{self.algorithm}/{self.selection}"


@dataclass(frozen=True)
class LatencyPlan:
    algorithms: tuple[str, ...] = ("threshold", "automata")
    selections: tuple[str, ...] = SELECTIONS
    levels: tuple[float, ...] = LEVELS
    robots: int = 30
    runs: int = 10
    seed: int = 0
    max_ticks: int = 3000
    loads: tuple[int, ...] = (100, 200, 300, 400)
    tick_ms: float = 20.0
    emulate_levels: tuple[float, ...] = ()  # the levels emulated (none: simulator only)
    emulate_runs: int = 1

    def cells(self) -> list[Cell]:
        return [
            Cell(a, s, rho) for a in self.algorithms for s in self.selections for rho in self.levels
        ]

    def lines(self) -> list[tuple[str, str]]:
        return [(a, s) for a in self.algorithms for s in self.selections]

    def config(self, algorithm: str, selection: str, ticks: int, repetition: int) -> RunConfig:
        """Repetition ``repetition`` of a line with the lag model's staleness ``ticks``
        (``swarm sim --runs 1 --seed SEED+r --obs-lag L --act-lag A``)."""
        world = WorldParams(loads=self.loads, max_ticks=self.max_ticks)
        obs_lag, act_lag = split(ticks)
        return RunConfig.of(
            algorithm,
            {"selection": selection},
            world=world,
            robots=self.robots,
            runs=1,
            seed=self.seed + repetition,
            timing=Timing(obs_lag, act_lag),
        )


@dataclass
class Emulated:
    """One asynchronous emulated run of a cell."""

    repetition: int
    makespan: float | None  # None: did not clear by max_ticks
    ticks: int
    staleness: dict | None  # swarm.orchestrator.analysis.staleness.work_staleness
    tick_ms: float | None  # the tick period it measured: wall time / ticks
    stalled: int = 0  # robots that stopped deciding (stalled_robots)
    error: str | None = None

    @property
    def matched(self) -> int | None:
        """The lag model's staleness nearest this run's measured mean (halves up)."""
        mean = (self.staleness or {}).get("mean")
        return None if mean is None else int(math.floor(mean + 0.5))


@dataclass
class Result:
    cell: Cell
    ticks: int  # the mapped L + A
    makespan: np.ndarray  # (R,), max_ticks for a run that did not clear
    cleared: np.ndarray
    optimum: np.ndarray  # the oracle's, without lags
    emulated: list[Emulated] = field(default_factory=list)

    @property
    def lags(self) -> tuple[int, int]:
        return split(self.ticks)


Progress = Callable[[str, int], None]


class Simulated:
    """The simulator's makespans of every line at every staleness asked for, each simulated
    once (all repetitions in one batch)."""

    def __init__(self, plan: LatencyPlan) -> None:
        self.plan = plan
        self._done: dict[tuple[str, str, int], tuple[np.ndarray, np.ndarray]] = {}
        self._optimum: dict[tuple[str, str], np.ndarray] = {}

    def at(self, algorithm: str, selection: str, ticks: int) -> tuple[np.ndarray, np.ndarray]:
        """(makespans, cleared) over the plan's repetitions."""
        key = (algorithm, selection, ticks)
        if key not in self._done:
            self.need([key])
        return self._done[key]

    def need(self, keys) -> None:
        from swarm.orchestrator.sim import simulate_many

        todo = sorted({k for k in keys if k not in self._done})
        runs = range(self.plan.runs)
        cfgs = [self.plan.config(a, s, k, r) for a, s, k in todo for r in runs]
        for i, result in enumerate(simulate_many(cfgs)):
            key = todo[i // self.plan.runs]
            old = self._done.get(key, (np.empty(0), np.empty(0, dtype=bool)))
            self._done[key] = (
                np.append(old[0], result.makespan.astype(float)),
                np.append(old[1], result.cleared.astype(bool)),
            )

    def optimum(self, algorithm: str, selection: str) -> np.ndarray:
        from swarm.orchestrator.sim import simulate_many

        key = (algorithm, selection)
        if key not in self._optimum:
            cfgs = [
                self.plan.config(algorithm, selection, 0, r).with_(algorithm="oracle")
                for r in range(self.plan.runs)
            ]
            self._optimum[key] = np.concatenate([r.makespan for r in simulate_many(cfgs)]).astype(
                float
            )
        return self._optimum[key]


def simulate_latency(
    plan: LatencyPlan, progress: Progress | None = None
) -> tuple[list[Result], Simulated]:
    """Every cell at its mapped lags."""
    sims = Simulated(plan)
    results = []
    for algorithm, selection in plan.lines():
        if progress:
            progress(f"simulating {algorithm}/{selection}", 0)
        mine = [c for c in plan.cells() if (c.algorithm, c.selection) == (algorithm, selection)]
        sims.need([(algorithm, selection, lag_ticks(c.level)) for c in mine])
        optimum = sims.optimum(algorithm, selection)
        for cell in mine:
            k = lag_ticks(cell.level)
            makespan, cleared = sims.at(algorithm, selection, k)
            results.append(Result(cell, k, makespan, cleared, optimum))
        if progress:
            progress("", len(mine))
    return results, sims


def emulate_latency(
    plan: LatencyPlan,
    results: list[Result],
    sims: Simulated,
    log_dir: Path,
    progress: Progress | None = None,
) -> None:
    """The emulated levels, asynchronously (one-way delay rho T / 2 each way, no jitter);
    fills each Result's ``emulated`` and simulates the matched lags it needs."""
    from swarm.environment.hub.emulation import Emulation
    from swarm.orchestrator.analysis.runlog import read_run
    from swarm.orchestrator.analysis.staleness import work_staleness
    from swarm.orchestrator.emulate.run import run_emulation

    log_dir.mkdir(parents=True, exist_ok=True)
    for result in results:
        cell = result.cell
        if cell.level not in plan.emulate_levels:
            continue
        delay = one_way_ms(cell.level, plan.tick_ms)
        emu = Emulation(tick_ms=plan.tick_ms, delay_ms=delay)
        for r in range(plan.emulate_runs):
            cfg = plan.config(cell.algorithm, cell.selection, 0, r)  # no lags: real delay
            name = f"{cell.algorithm}-{cell.selection}-rho{cell.level:g}-r{r}"
            if progress:
                progress(f"emulating {name}", 0)
            path = log_dir / f"{name}.mcap"
            path.unlink(missing_ok=True)
            summary = run_emulation(
                cfg, emu, run_id=name, host="127.0.0.1", port=0, spawn=cfg.robots,
                log_path=path, live=False, say=lambda _text: None,
            )  # fmt: skip
            if summary.get("error") or not summary.get("ticks"):
                why = summary.get("error") or "no ticks"
                result.emulated.append(Emulated(r, None, 0, None, None, error=str(why)))
                continue
            ticks = int(summary["ticks"])
            cleared = bool(summary.get("cleared"))
            makespan = summary.get("makespan") if cleared else None
            run = read_run(path)
            staleness = work_staleness(run, makespan or ticks)
            wall = summary.get("wall_s")
            tick_ms = 1000 * wall / ticks if wall else None
            stalled = stalled_robots(run.choices, cfg.robots, ticks, cell.level)
            done = None if makespan is None else float(makespan)
            result.emulated.append(Emulated(r, done, ticks, staleness, tick_ms, stalled))
        matched = [e.matched for e in result.emulated if e.matched is not None]
        sims.need([(cell.algorithm, cell.selection, k) for k in matched])
        if progress:
            progress("", 0)


def emulated_summary(result: Result, sims: Simulated) -> dict:
    """The emulated runs of a cell against the simulator: their mean makespan, measured
    staleness, and whether the mean is inside the simulator's 95% prediction interval (for
    the mean of as many runs) at the mapped lags and at the matched ones."""
    runs = [e for e in result.emulated if e.error is None]
    if not runs:
        return {}
    cell, plan = result.cell, sims.plan
    makespans = [plan.max_ticks if e.makespan is None else e.makespan for e in runs]
    mean = float(np.mean(makespans))
    stale = [e.staleness for e in runs if e.staleness and e.staleness["mean"] is not None]
    out = {
        "runs": len(runs),
        "makespan": mean,
        "cleared": float(np.mean([e.makespan is not None for e in runs])),
        "staleness_mean": float(np.mean([s["mean"] for s in stale])) if stale else None,
        "staleness_p90": float(np.mean([s["p90"] for s in stale])) if stale else None,
        "staleness_max": max(s["max"] for s in stale) if stale else None,
        "persisted_share": float(np.mean([s["persisted_share"] for s in stale])) if stale else None,
        "tick_ms": float(np.mean([e.tick_ms for e in runs if e.tick_ms])) if runs else None,
        "stalled": sum(e.stalled for e in runs),
    }
    if out["tick_ms"]:
        out["rho_effective"] = cell.level * plan.tick_ms / out["tick_ms"]
    lo, hi = prediction(result.makespan, len(runs))
    out.update(mapped_lo=lo, mapped_hi=hi, inside_mapped=bool(lo <= mean <= hi))
    matched = None
    if out["staleness_mean"] is not None:
        matched = int(math.floor(out["staleness_mean"] + 0.5))
    out["matched"] = matched
    if matched is not None:
        values, _ = sims.at(cell.algorithm, cell.selection, matched)
        lo, hi = prediction(values, len(runs))
        out.update(
            matched_mean=float(values.mean()),
            matched_same_seed=float(values[: len(runs)].mean()),
            matched_lo=lo,
            matched_hi=hi,
            inside_matched=bool(lo <= mean <= hi),
        )
    return out


def row(result: Result, sims: Simulated) -> dict:
    c, plan = result.cell, sims.plan
    m = summarize(result.makespan)
    lo, hi = prediction(result.makespan)
    e = emulated_summary(result, sims)
    obs_lag, act_lag = result.lags
    return {
        "algorithm": c.algorithm,
        "selection": c.selection,
        "rho": c.level,
        "tick_ms": plan.tick_ms,
        "one_way_ms": one_way_ms(c.level, plan.tick_ms),
        "obs_lag": obs_lag,
        "act_lag": act_lag,
        "runs": len(result.makespan),
        "cleared": float(result.cleared.mean()),
        "makespan_mean": m["mean"],
        "makespan_ci95_lo": m["ci95"][0],
        "makespan_ci95_hi": m["ci95"][1],
        "makespan_pi95_lo": lo,
        "makespan_pi95_hi": hi,
        "optimum": float(result.optimum.mean()),
        "emulated_runs": e.get("runs", 0),
        "emulated_makespan": e.get("makespan"),
        "emulated_cleared": e.get("cleared"),
        "emulated_tick_ms": e.get("tick_ms"),
        "rho_effective": e.get("rho_effective"),
        "stalled_robots": e.get("stalled"),
        "staleness_mean": e.get("staleness_mean"),
        "staleness_p90": e.get("staleness_p90"),
        "staleness_max": e.get("staleness_max"),
        "persisted_share": e.get("persisted_share"),
        "inside_mapped": e.get("inside_mapped"),
        "matched_lag": e.get("matched"),
        "matched_makespan_mean": e.get("matched_mean"),
        "matched_same_seed": e.get("matched_same_seed"),
        "matched_pi95_lo": e.get("matched_lo"),
        "matched_pi95_hi": e.get("matched_hi"),
        "inside_matched": e.get("inside_matched"),
    }


COLUMNS = (
    "algorithm", "selection", "rho", "tick_ms", "one_way_ms", "obs_lag", "act_lag", "runs",
    "cleared", "makespan_mean", "makespan_ci95_lo", "makespan_ci95_hi", "makespan_pi95_lo",
    "makespan_pi95_hi", "optimum", "emulated_runs", "emulated_makespan", "emulated_cleared",
    "emulated_tick_ms", "rho_effective", "stalled_robots", "staleness_mean", "staleness_p90",
    "staleness_max", "persisted_share", "inside_mapped", "matched_lag", "matched_makespan_mean",
    "matched_same_seed", "matched_pi95_lo", "matched_pi95_hi", "inside_matched",
)  # fmt: skip
