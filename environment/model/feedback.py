"""What each robot learns from a closed tick (docs/model.md step 5), and what it was sent to decide.

The environment computes the feedback; each robot applies it to its own state
when the next observation carries it. Pure: numpy and the world core, no Zenoh.
"""

from __future__ import annotations

import numpy as np

from swarm.environment.model import world

# (tick, credited, reward, performed) of "no feedback yet": first tick, or just joined
NONE = (-1, -1, 0, -1)
Feedback = tuple[int, int, int, int]


DEPTH = 64  # ticks of sent observations kept beyond the lag: older choices judge on zeros


class SentObservations:
    """The observation row and feedback sent to each robot, for the last ``depth`` ticks.

    A choice is judged (LA reward) on the observation it answered, however late.
    """

    def __init__(self, depth: int = DEPTH) -> None:
        self.depth = depth
        self._by_tick: dict[int, dict[int, tuple[list[float], Feedback]]] = {}

    def open(self, tick: int) -> None:
        self._by_tick[tick] = {}
        self._by_tick.pop(tick - self.depth, None)

    def put(self, tick: int, robot: int, row: list[float], feedback: Feedback) -> None:
        self._by_tick[tick][robot] = (row, feedback)

    def put_many(self, tick: int, items) -> None:
        """``put(tick, robot, row, feedback)`` for each ``(robot, row, feedback)``."""
        opened = self._by_tick[tick]
        for robot, row, fb in items:
            opened[robot] = (row, fb)

    def get(self, tick: int, robot: int) -> tuple[list[float], Feedback] | None:
        return self._by_tick.get(tick, {}).get(robot)


def after_work(
    tick: int,
    ids: np.ndarray,
    choice: np.ndarray,
    seen: list[list[float]],
    work: world.Work,
    n_tasks: int,
) -> dict[int, Feedback]:
    """Each member's (tick, credited, reward, performed) for tick ``tick``, whose work is ``work``.

    The same three for every policy (the policy contract, docs/policies.md): the
    task credited (the task it worked on, -1 none), the reward of eq. 10 judged on
    ``seen``, the counts the robot perceived when it decided that task (its
    commitment's observation, however stale), and the task it performed (eqs. 2-3;
    -1 none).
    """
    members = ids.tolist()
    stimulus = np.asarray(seen, dtype=np.float64).reshape(len(members), n_tasks)
    reward = world.rewards(stimulus, choice, work.robots_on)
    return {
        r: (tick, int(c), int(b), int(p))
        for r, c, b, p in zip(members, choice, reward, work.performed, strict=True)
    }
