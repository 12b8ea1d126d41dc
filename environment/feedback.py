"""What each robot learns from a closed tick (docs/model.md step 5), and what it was sent to decide.

The environment computes the feedback; each robot applies it to its own state
when the next observation carries it. Pure: numpy and the world core, no Zenoh.
"""

from __future__ import annotations

import numpy as np

from environment import world
from environment.tally import Counted

# (tick, credited, reward, performed) of "no feedback yet": first tick, or just joined
NONE = (-1, -1, 0, -1)
Feedback = tuple[int, int, int, int]


class SentObservations:
    """The observation row and feedback sent to each robot, for the open and the last tick.

    A choice counts at most one tick late, so older ticks are forgotten.
    """

    def __init__(self) -> None:
        self._by_tick: dict[int, dict[int, tuple[list[float], Feedback]]] = {}

    def open(self, tick: int) -> None:
        self._by_tick[tick] = {}
        self._by_tick.pop(tick - 2, None)

    def put(self, tick: int, robot: int, row: list[float], feedback: Feedback) -> None:
        self._by_tick[tick][robot] = (row, feedback)

    def get(self, tick: int, robot: int) -> tuple[list[float], Feedback] | None:
        return self._by_tick.get(tick, {}).get(robot)


def after_work(
    tick: int,
    ids: np.ndarray,
    choice: np.ndarray,
    counted: dict[int, Counted],
    sent: SentObservations,
    work: world.Work,
    n_tasks: int,
) -> dict[int, Feedback]:
    """Each member's (tick, credited, reward, performed) for tick ``tick``, whose work is ``work``.

    The same three for every policy (the policy contract, docs/policies.md): the
    task credited (its counted choice, -1 none), the reward of eq. 10 judged on the
    counts the robot perceived when it decided (a late choice: the observation it
    answered), and the task it performed (eqs. 2-3; -1 none).
    """
    members = ids.tolist()
    zeros = [0.0] * n_tasks
    rows = [sent.get(counted[r].decided_tick, r)[0] if r in counted else zeros for r in members]
    stimulus = np.asarray(rows, dtype=np.float64).reshape(len(members), n_tasks)
    reward = world.rewards(stimulus, choice, work.robots_on)
    return {
        r: (tick, int(c), int(b), int(p))
        for r, c, b, p in zip(members, choice, reward, work.performed, strict=True)
    }
