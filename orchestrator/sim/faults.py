"""The fault schedule of a batch of runs, tick by tick: who is alive, cut off, or lost a message.

The same schedule as the environment process computes for run 0
(``swarm.environment.model.faults``): at the start of tick t the robots whose restart is due
come back, then the crashes of t kill robots among those alive, then the
partitions of t cut robots off, then each link direction loses its message or
not. A robot *decides* at t when it is alive, not cut off and its observation
arrived; its choice *counts* when its choice arrived too. With an observation lag L
the observation it decides on at t is the one of t - L: the environment has one for
it only if it was a member then (a robot that crashed and came back has none of the
ticks it was dead), as the environment process keeps them.
"""

from __future__ import annotations

import collections
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarm.environment.model.faults import (
    Crash,
    FaultModel,
    Links,
    crash_victims,
    link_keys,
    partition_members,
)
from swarm.orchestrator.sim.keys import seed_and_run


@dataclass
class TickFaults:
    """One tick's faults for some runs: (R, N) masks."""

    alive: np.ndarray  # members of the run (not crashed)
    decides: np.ndarray  # alive, not cut off, and its observation arrived
    counts: np.ndarray  # ... and its choice arrived
    restarted: np.ndarray  # came back at the start of this tick
    cut: np.ndarray  # cut off by a partition this tick
    sent: np.ndarray  # alive, and a member at tick - L: the environment has an observation
    crashed: np.ndarray  # died at the start of this tick

    def take(self, rows: np.ndarray) -> TickFaults:
        masks = (self.alive, self.decides, self.counts, self.restarted, self.cut, self.sent,
                 self.crashed)  # fmt: skip
        return TickFaults(*(a[rows] for a in masks))


class BatchFaults:
    """The schedule of the runs of a chunk; :meth:`advance` once per tick, in order.

    ``models`` is one fault model for every run, or one per segment: the runs of
    a batch may each have their own (a sweep's every fault level steps as one
    batch, which pays the per-tick cost once). A run's schedule is then the one
    its model makes alone: its loss rule is an array over the runs, its
    partitions and crashes touch its own rows only.
    """

    def __init__(
        self,
        models: FaultModel | Sequence[FaultModel],
        segments: list[tuple[int, np.ndarray]],
        robots: int,
        lag: int = 0,
    ):
        if isinstance(models, FaultModel):
            models = [models] * len(segments)
        self.robots = robots
        seed, run = seed_and_run(segments)
        self.seed, self.run = seed[:, 0], run[:, 0]
        distinct = list(dict.fromkeys(models))  # in order of first use
        sizes = [len(r) for _, r in segments]
        self.model = np.repeat([distinct.index(m) for m in models], sizes)  # per run
        per_run = [distinct[i] for i in self.model]
        ids = np.arange(robots)
        keys = link_keys(seed, run, ids)  # (2, R, N): every segment at once, as in Keys
        one = len(distinct) == 1
        self.links = Links(distinct[0], keys) if one else Links.per_run(per_run, keys)
        runs = len(self.seed)
        self.alive = np.ones((runs, robots), dtype=bool)
        # partition i of a model cuts the same robots all through its window: drawn once,
        # and the partitions of one window (of any model) are one mask
        self.cut_by: dict[tuple[int, int], np.ndarray] = {}  # (start, end) -> (R, N)
        for m, model in enumerate(distinct):
            rows = np.flatnonzero(self.model == m)
            for i, p in enumerate(model.partitions):
                cut = self.cut_by.setdefault((p.start, p.end), np.zeros_like(self.alive))
                for row in rows:
                    seed, run = int(self.seed[row]), int(self.run[row])
                    cut[row] = partition_members(p, i, seed, run, robots)
        self.crashes: dict[int, list[tuple[int, Crash]]] = {}  # tick -> (model, crash), in order
        for m, model in enumerate(distinct):
            for crash in model.crashes:
                self.crashes.setdefault(crash.tick, []).append((m, crash))
        self.fresh = np.array(  # a restart is a new process with the initial state
            [m.restart == "fresh" and any(c.restart_after for c in m.crashes) for m in per_run],
            dtype=bool,
        ).reshape(runs)
        self.back_at: dict[int, np.ndarray] = {}  # tick -> (R, N) robots to restart then
        self.members: collections.deque = collections.deque(maxlen=lag + 1)  # alive, by tick

    def advance(self, tick: int) -> TickFaults:
        runs = len(self.seed)
        restarted = self.back_at.pop(tick, None)
        if restarted is None:
            restarted = np.zeros((runs, self.robots), dtype=bool)
        self.alive |= restarted
        crashed = np.zeros_like(self.alive)
        for m, crash in self.crashes.get(tick, ()):
            killed = np.zeros_like(self.alive)
            for row in np.flatnonzero(self.model == m):
                alive = np.flatnonzero(self.alive[row])
                victims = crash_victims(
                    int(self.seed[row]), tick, crash.count, alive, int(self.run[row])
                )
                killed[row, victims] = True
            self.alive &= ~killed
            crashed |= killed
            if crash.restart_tick is not None:
                back = self.back_at.setdefault(crash.restart_tick, np.zeros_like(killed))
                back |= killed
        cut = np.zeros_like(self.alive)
        for (start, end), members in self.cut_by.items():
            if start <= tick < end:
                cut |= members
        lost = self.links.lost(tick)
        self.members.append(self.alive.copy())
        sent = self.alive & self.members[0]  # a member when the observation was made
        decides = sent & ~cut & ~lost[0]
        counts = decides & ~lost[1]
        return TickFaults(self.alive.copy(), decides, counts, restarted, cut, sent, crashed)

    def keep(self, rows: np.ndarray) -> None:
        """Forget every run but ``rows`` (a mask)."""
        self.seed, self.run, self.alive = self.seed[rows], self.run[rows], self.alive[rows]
        self.model, self.fresh = self.model[rows], self.fresh[rows]
        self.links.keep(rows)
        self.cut_by = {w: m[rows] for w, m in self.cut_by.items()}
        self.back_at = {t: m[rows] for t, m in self.back_at.items()}
        self.members = collections.deque(
            (m[rows] for m in self.members), maxlen=self.members.maxlen
        )
