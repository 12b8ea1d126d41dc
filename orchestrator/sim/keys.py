"""The batch simulator's stream keys: the fixed parts of every stream some runs draw from,
stored task-major (the per-task slices contiguous). The values are the core's
(``swarm.environment.model.streams``, ``swarm.robot.policy.RobotKeys``); only the memory order
differs."""

from __future__ import annotations

import numpy as np

from swarm.environment.model import streams
from swarm.environment.model.streams import Purpose
from swarm.robot.policy import RobotKeys


def task_major(x: np.ndarray) -> np.ndarray:
    """The same (..., K) values, stored with the last axis outermost in memory."""
    return np.moveaxis(np.ascontiguousarray(np.moveaxis(x, -1, 0)), 0, -1)


class Keys:
    """The fixed parts of every stream some runs draw from, task-major.

    ``segments`` are (seed, run indices) pairs, one per configuration. The values
    are those of :meth:`RobotKeys.make` and :func:`streams.stream_key`; only the
    memory order differs, and the per-task keys are finished on demand.
    """

    def __init__(self, segments: list[tuple[int, np.ndarray]], robots: int, n_tasks: int):
        ids, tasks = np.arange(robots), np.arange(n_tasks)
        half = (n_tasks + 1) // 2  # observe() reads the noise keys of the lower half only
        # every segment at once: the seed is a column like the run (the same bits as one
        # call per segment, and one call for a batch of hundreds of configurations)
        seed, run = seed_and_run(segments)
        noise = np.zeros((n_tasks, len(run), robots), dtype=np.uint64)  # the upper half untouched
        task = tasks[:half, None, None]
        streams.stream_key(seed, run, Purpose.NOISE, ids, task, out=noise[:half])
        self.robot = RobotKeys(
            init=streams.DeferredKey(
                streams.fold_robot(seed, run, Purpose.THRESHOLD_INIT, robot=ids), n_tasks
            ),
            select=streams.stream_key(seed, run, Purpose.SELECT, robot=ids),
            tie_break=streams.DeferredKey(
                streams.fold_robot(seed, run, Purpose.TIE_BREAK, robot=ids), n_tasks
            ),
            policy=streams.DeferredKey(
                streams.fold_robot(seed, run, Purpose.POLICY, robot=ids), n_tasks
            ),
        )
        self.noise = np.moveaxis(noise, 0, -1)
        self.arrival = streams.stream_key(seed, run, Purpose.ARRIVAL, task=tasks)

    def keep(self, rows: np.ndarray) -> None:
        """Forget every run but ``rows`` (a mask); the initialisation key is gone by then."""
        r = self.robot
        self.robot = RobotKeys(None, r.select[rows], r.tie_break.take(rows), r.policy.take(rows))
        self.noise, self.arrival = task_major(self.noise[rows]), self.arrival[rows]


def seed_and_run(segments: list[tuple[int, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """(R, 1) int64 columns of the seed and the run index of every run of ``segments``."""
    seed = np.concatenate([np.full(len(r), s, dtype=np.int64) for s, r in segments])
    run = np.concatenate([np.asarray(r, dtype=np.int64) for _, r in segments])
    return seed[:, None], run[:, None]
