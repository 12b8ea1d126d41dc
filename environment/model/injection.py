"""The run's fault schedule as the environment applies it: run 0 of the seed, robot by robot.

The same draws as the batch simulator's (``swarm.environment.model.faults``): each tick the
environment asks :meth:`Injection.open` which robots are cut off and whose
observation is lost (it then sends them nothing), and :meth:`choice_lost`
whether a choice that arrived was lost on its way (it then counts nothing).
Duplicated observations are the emulator's own fault. Pure numpy; no bus.
"""

from __future__ import annotations

import numpy as np

from swarm.environment.model import streams
from swarm.environment.model.faults import FaultModel, Links, link_keys, partition_members
from swarm.environment.model.streams import Purpose

KEPT_TICKS = 64  # the link draws of the choices that may still arrive (their send ticks)


class Injection:
    def __init__(self, model: FaultModel, seed: int, n_robots: int, duplicate: float = 0.0):
        self.model, self.duplicate = model, duplicate
        ids = np.arange(n_robots)
        self.links = Links(model, link_keys(seed, 0, ids))
        self.cut_by = [
            partition_members(p, i, seed, 0, n_robots) for i, p in enumerate(model.partitions)
        ]
        self.duplicate_key = streams.stream_key(seed, 0, Purpose.DUPLICATE, robot=ids)
        self._lost: dict[int, np.ndarray] = {}  # tick -> (2, N)
        self.cut = np.zeros(n_robots, dtype=bool)

    def open(self, tick: int) -> tuple[np.ndarray, np.ndarray]:
        """(cut, obs_lost), (N,) bool each, for tick ``tick`` (call once per tick, in order)."""
        lost = self.links.lost(tick)
        self._lost[tick] = lost
        self._lost.pop(tick - KEPT_TICKS, None)
        cut = np.zeros_like(self.cut)
        for part, members in zip(self.model.partitions, self.cut_by, strict=True):
            if part.start <= tick < part.end:
                cut |= members
        self.cut = cut
        return cut, lost[0]

    def partition_news(self, tick: int) -> list[tuple[str, int, list[int]]]:
        """("start" or "end", partition index, robots) for the partitions that start or end
        at ``tick``, for the log."""
        news = []
        for i, (part, members) in enumerate(zip(self.model.partitions, self.cut_by, strict=True)):
            for what, at in (("start", part.start), ("end", part.end)):
                if at == tick:
                    news.append((what, i, np.flatnonzero(members).tolist()))
        return news

    def choice_lost(self, robot: int, decided_tick: int) -> bool:
        """The choice ``robot`` decided at ``decided_tick`` was lost (or sent while cut off)."""
        lost = self._lost.get(decided_tick)
        return lost is not None and bool(lost[1, robot])

    def duplicate_obs(self, robot: int, tick: int) -> bool:
        if self.duplicate <= 0:
            return False
        u = streams.uniform(self.duplicate_key[robot : robot + 1], 2 * tick)[0]
        return bool(u < self.duplicate)
