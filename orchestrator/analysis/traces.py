"""Conformance checks as library functions (as PettingZoo ships ``parallel_seed_test``).

:func:`trace_differences` compares an emulated run's log with the batch
simulator's trajectory for the same configuration and seed, tick by tick: the
world (loads, arrivals, work, robots per task) and every robot's choice. An
empty list means the two backends agree; in lockstep they must, whatever the
faults and lags (the emulator applies the simulator's draws of them).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarm.orchestrator.analysis.runlog import COUNTED, read_run
from swarm.orchestrator.config import RunConfig
from swarm.orchestrator.sim import TickRecord, simulate


def simulated_trace(cfg: RunConfig) -> list[TickRecord]:
    ticks: list[TickRecord] = []
    simulate(cfg.with_(runs=1), on_tick=ticks.append)
    return ticks


def trace_differences(log_path: str | Path, cfg: RunConfig, limit: int = 20) -> list[str]:
    """Human-readable differences between the log and ``swarm sim --runs 1`` (at most ``limit``).

    Tick by tick: the world (loads, arrivals, work, robots per task, robots alive) and every
    robot's decision: a robot that got its observation decided the simulator's task, and it
    counted exactly when its choice arrived; a robot that did not (crashed, cut off, its
    observation lost) has no decision in the log at all. A decision is logged under the
    tick of the observation it was made on (``obs_lag`` ticks before the tick it was made
    in). A resumed run's log is read with its later segments, as one run (runlog.read_run)."""
    run = read_run(log_path)
    worlds = {w["tick"]: w for w in run.world}
    decisions: dict[tuple[int, int], tuple[int, bool]] = {}  # (robot, tick) -> (task, counted)
    for robot, rows in run.choices.items():
        for tick, task, status, _ in rows:
            decisions[(robot, tick)] = (task, status in COUNTED)
    lag = cfg.timing.obs_lag if cfg.timing is not None else 0
    out: list[str] = []
    expected = simulated_trace(cfg)
    if len(worlds) != len(expected):
        out.append(f"the log has {len(worlds)} ticks, the simulator {len(expected)}")
    for rec in expected:
        got = worlds.get(rec.tick)
        if got is None:
            out.append(f"tick {rec.tick}: missing from the log")
            continue
        alive = cfg.robots if rec.alive is None else rec.alive
        for name, want in (
            ("loads", rec.loads),
            ("arrivals", rec.arrivals),
            ("work", rec.done),
            ("robots_on", rec.robots_on),
            ("alive", np.asarray(alive)),
        ):
            if not np.array_equal(np.asarray(got.get(name)), want):
                out.append(f"tick {rec.tick}: {name} {got.get(name)} != simulated {want.tolist()}")
        made = rec.choice if rec.made is None else rec.made
        for robot in range(cfg.robots if rec.tick >= lag else 0):  # nothing seen before L
            logged = decisions.get((robot, rec.tick - lag))
            if rec.decides is not None and not rec.decides[robot]:
                if logged is not None:
                    out.append(f"tick {rec.tick}: robot {robot} decided; simulated, it could not")
                continue
            counted = True if rec.counts is None else bool(rec.counts[robot])
            want = (int(made[robot]), counted)
            if logged != want:
                out.append(
                    f"tick {rec.tick}: robot {robot} chose {logged} (task, counted), "
                    f"simulated {want}"
                )
        if len(out) >= limit:
            break
    return out[:limit]
