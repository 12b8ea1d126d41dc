"""Commitments and the lag model for the rows of a chunk (``swarm.environment.model.timing``).

What the batch simulator steps when a run has faults or lags: each robot's
commitment (the task it works on until a newer choice replaces it), the
observations it has yet to decide on (``obs_lag``), the choices on their way
(``act_lag``) and the feedback on its way back. The order of a tick t is the
environment's: commitments due at t take effect, robots work on their
commitments, the feedback of t is kept; robots that receive the observation of
tick t + 1 - L learn the feedback of tick t - L from it, then decide on it.
"""

from __future__ import annotations

import collections

import numpy as np

from swarm.environment.model.timing import Timing
from swarm.robot.policy import Feedback


class Pipeline:
    def __init__(self, timing: Timing, runs: int, robots: int, n_tasks: int) -> None:
        self.timing = timing
        self.lag, self.act = timing.obs_lag, timing.act_lag
        self.stimuli: collections.deque = collections.deque(maxlen=self.lag + 1)
        self.feedback: dict[int, Feedback] = {}  # tick -> what the robots learn from it
        self.pending: dict[int, tuple] = {}  # effect tick -> (task, obs tick, arrived, stimulus)
        self.task = np.full((runs, robots), -1, dtype=np.int64)  # the commitments
        self.obs = np.full((runs, robots), -1, dtype=np.int64)  # the tick each was decided on
        self.seen = np.zeros((runs, robots, n_tasks))  # what each was decided on (LA reward)
        self.born = np.zeros((runs, robots), dtype=np.int64)  # a (re)started process's tick

    def decision(self, tick: int, stimulus: np.ndarray):
        """Keep this tick's stimulus; (tick decided on, its stimulus) for the robots' decision
        at ``tick``, or None before the first observation reaches them."""
        self.stimuli.append(stimulus)
        seen = tick - self.lag
        return None if seen < 0 else (seen, self.stimuli[0])

    def send(self, tick: int, task: np.ndarray, seen: int, arrived: np.ndarray, stimulus) -> None:
        """The choices made at ``tick`` (on the observation of ``seen``) reach the environment
        at tick + act_lag, those that ``arrived``."""
        self.pending[tick + self.act] = (task, seen, arrived, stimulus)

    def commit(self, tick: int) -> np.ndarray:
        """The choices due at ``tick`` replace their robots' commitments; the mask of those."""
        due = self.pending.pop(tick, None)
        if due is None:
            return np.zeros(self.task.shape, dtype=bool)
        task, seen, arrived, stimulus = due
        # masked copies, not fancy indexing: the same values, without gathering the
        # (task-major, strided) stimulus of every arrived robot into a temporary first
        np.copyto(self.task, task, where=arrived)
        np.copyto(self.obs, seen, where=arrived)
        np.copyto(self.seen, stimulus, where=arrived[..., None])
        return arrived

    def working(self, tick: int, alive: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        """The task each robot works on at ``tick`` (-1 idle)."""
        task = np.where(alive, self.task, -1)
        if self.timing.on_silence == "idle":
            task = np.where(fresh, task, -1)
        k = self.timing.max_staleness
        if k is not None:
            task = np.where(tick - self.obs > k, -1, task)
        return task

    def forget(self, crashed: np.ndarray) -> None:
        """Robots that died: their choices on the way reach no one (the environment forgets
        a crashed robot's pending commitments, and a new process starts without them)."""
        self.pending = {
            t: (task, seen, arrived & ~crashed, stimulus)
            for t, (task, seen, arrived, stimulus) in self.pending.items()
        }

    def restart(self, tick: int, restarted: np.ndarray) -> None:
        """New processes: no commitment, and no feedback from before they started."""
        self.task[restarted], self.obs[restarted] = -1, -1
        self.born[restarted] = tick

    def learning(self, tick: int) -> tuple[Feedback | None, np.ndarray | None]:
        """At the end of ``tick``: the feedback the next observation carries (of tick - L), and
        who may learn it (robots of then, still the same process); None before there is one."""
        fb = self.feedback.pop(tick - self.lag, None)
        return fb, None if fb is None else self.born <= tick - self.lag

    def staleness(self, tick: int, working: np.ndarray) -> np.ndarray:
        """Ticks since the observation each robot's work of ``tick`` was decided on (-1 idle)."""
        return np.where(working >= 0, tick - self.obs, -1)

    def keep(self, rows: np.ndarray) -> None:
        """Forget every run but ``rows`` (a mask)."""
        self.stimuli = collections.deque((s[rows] for s in self.stimuli), maxlen=self.lag + 1)
        self.feedback = {
            t: Feedback(f.performed[rows], f.credited[rows], f.reward[rows])
            for t, f in self.feedback.items()
        }
        self.pending = {
            t: (task[rows], seen, arrived[rows], stim[rows])
            for t, (task, seen, arrived, stim) in self.pending.items()
        }
        self.task, self.obs = self.task[rows], self.obs[rows]
        self.seen, self.born = self.seen[rows], self.born[rows]
