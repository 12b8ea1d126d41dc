"""Conformance checks as library functions (as PettingZoo ships ``parallel_seed_test``).

:func:`trace_differences` compares an emulated run's log with the batch
simulator's trajectory for the same configuration and seed, tick by tick: the
world (loads, arrivals, work, robots per task) and every robot's choice. An
empty list means the two backends agree; in lockstep with no injected faults
they must.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orchestrator.analysis.logread import iter_messages
from orchestrator.analysis.runlog import read_run, run_metadata, segments_of
from orchestrator.config import RunConfig
from orchestrator.sim import TickRecord, simulate


def simulated_trace(cfg: RunConfig) -> list[TickRecord]:
    ticks: list[TickRecord] = []
    simulate(cfg.with_(runs=1), on_tick=ticks.append)
    return ticks


def trace_differences(log_path: str | Path, cfg: RunConfig, limit: int = 20) -> list[str]:
    """Human-readable differences between the log and ``swarm sim --runs 1`` (at most ``limit``).

    A resumed run's log is read with its later segments, as one run (runlog.read_run)."""
    worlds: dict[int, dict] = {}
    choices: dict[tuple[int, int], int] = {}
    meta, _ = run_metadata(log_path)
    segmented = len(segments_of(log_path, meta)) > 1
    if segmented:
        run = read_run(log_path)
        worlds = {w["tick"]: w for w in run.world}
        for robot, rows in run.choices.items():
            choices.update({(robot, tick): task for tick, task, _, _ in rows})
    for msg in () if segmented else iter_messages(log_path):
        if msg.topic == "/world":
            worlds[msg.data["tick"]] = msg.data
        elif msg.topic.startswith("/robot/") and msg.topic.endswith("/choice"):
            choices[(int(msg.topic.split("/")[2]), msg.data["tick"])] = msg.data["task"]
    out: list[str] = []
    expected = simulated_trace(cfg)
    if len(worlds) != len(expected):
        out.append(f"the log has {len(worlds)} ticks, the simulator {len(expected)}")
    for rec in expected:
        got = worlds.get(rec.tick)
        if got is None:
            out.append(f"tick {rec.tick}: missing from the log")
            continue
        for name, want in (
            ("loads", rec.loads),
            ("arrivals", rec.arrivals),
            ("work", rec.done),
            ("robots_on", rec.robots_on),
        ):
            if not np.array_equal(np.asarray(got[name]), want):
                out.append(f"tick {rec.tick}: {name} {got[name]} != simulated {want.tolist()}")
        for robot, task in enumerate(rec.choice.tolist()):
            logged = choices.get((robot, rec.tick))
            if logged != task:
                out.append(f"tick {rec.tick}: robot {robot} chose {logged}, simulated {task}")
        if len(out) >= limit:
            break
    return out[:limit]
