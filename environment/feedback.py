"""What each robot learns from a closed tick (docs/model.md step 5), and what it was sent to decide.

The environment computes the feedback; each robot applies it to its own state
when the next observation carries it. Pure: numpy and the world core, no Zenoh.
"""

from __future__ import annotations

import numpy as np

from environment import world
from environment.tally import Counted

NONE = (-1, -1, 0)  # (tick, task, reward) of "no feedback yet": first tick, or just joined


class SentObservations:
    """The observation row and feedback sent to each robot, for the open and the last tick.

    A choice counts at most one tick late, so older ticks are forgotten.
    """

    def __init__(self) -> None:
        self._by_tick: dict[int, dict[int, tuple[list[float], tuple[int, int, int]]]] = {}

    def open(self, tick: int) -> None:
        self._by_tick[tick] = {}
        self._by_tick.pop(tick - 2, None)

    def put(self, tick: int, robot: int, row: list[float], feedback: tuple[int, int, int]) -> None:
        self._by_tick[tick][robot] = (row, feedback)

    def get(self, tick: int, robot: int) -> tuple[list[float], tuple[int, int, int]] | None:
        return self._by_tick.get(tick, {}).get(robot)


def after_work(
    algorithm: str,
    tick: int,
    ids: np.ndarray,
    choice: np.ndarray,
    counted: dict[int, Counted],
    sent: SentObservations,
    work: world.Work,
    n_tasks: int,
) -> dict[int, tuple[int, int, int]]:
    """Each member's (tick, task, reward) for tick ``tick``, whose work is ``work``.

    RTM (eqs. 2-3): the task the robot performed (-1: none). LA (eqs. 5-6, 10):
    the task it was credited with and its reward, judged on the counts the robot
    perceived when it decided (a late choice: the observation it answered).
    """
    members = ids.tolist()
    if algorithm != "automata":
        return {r: (tick, int(p), 0) for r, p in zip(members, work.performed, strict=True)}
    zeros = [0.0] * n_tasks
    rows = [sent.get(counted[r].decided_tick, r)[0] if r in counted else zeros for r in members]
    stimulus = np.asarray(rows, dtype=np.float64).reshape(len(members), n_tasks)
    reward = world.rewards(stimulus, choice, work.robots_on)
    return {r: (tick, int(c), int(b)) for r, c, b in zip(members, choice, reward, strict=True)}
