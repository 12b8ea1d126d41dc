"""Which choices count for which tick, and the message counters of a run.

Pure bookkeeping, no Zenoh. A choice for tick t that arrives

- while t is open counts for t (``in_time``);
- during t + 1 is *late*: in asynchronous mode it counts for the tick it arrives
  in unless the robot's own choice for t + 1 arrives too (the fresher one wins);
  in lockstep it is dropped (the robot already counted as idle for t);
- later than that is for a tick long gone, and is rejected.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field

IN_TIME, LATE, DROPPED = "in_time", "late", "dropped"


@dataclass
class Counted:
    task: int
    decided_tick: int  # the tick whose observation the robot answered
    status: str  # IN_TIME or LATE


@dataclass
class Tally:
    """The choices collected for the open tick."""

    tick: int
    lockstep: bool
    n_tasks: int
    expected: set[int] = field(default_factory=set)  # lockstep: members still to answer
    counted: dict[int, Counted] = field(default_factory=dict)

    def check(self, robot: int, tick: int, task: int, members) -> tuple[str, str | None]:
        """(fault code, why) this choice must be rejected, or ("", None) if it is acceptable."""
        if robot not in members:
            return "not_member", f"robot {robot} is not a member (never joined, left or crashed)"
        if not -1 <= task < self.n_tasks:
            return "unknown_task", f"unknown task index {task} (tasks are 0..{self.n_tasks - 1})"
        if tick > self.tick:
            return "future_tick", f"choice for future tick {tick} (open tick is {self.tick})"
        if tick < self.tick - 1:
            return "long_gone", f"choice for tick {tick}, long gone (open tick is {self.tick})"
        previous = self.counted.get(robot)
        if previous is not None and previous.decided_tick == tick:
            return "duplicate", f"duplicate choice for tick {tick}"
        return "", None

    def offer(self, robot: int, tick: int, task: int) -> str:
        """Record an accepted choice; returns how it counts (IN_TIME, LATE or DROPPED)."""
        if tick == self.tick:
            self.counted[robot] = Counted(task, tick, IN_TIME)
            self.expected.discard(robot)
            return IN_TIME
        if self.lockstep or robot in self.counted:  # lockstep, or a fresher one is in
            return DROPPED
        self.counted[robot] = Counted(task, tick, LATE)
        return LATE

    def forget(self, robot: int) -> None:
        """A robot left or crashed: stop waiting for it; its choice no longer counts."""
        self.expected.discard(robot)
        self.counted.pop(robot, None)

    @property
    def complete(self) -> bool:
        return not self.expected


@dataclass
class Counters:
    obs_sent: int = 0
    choices_in_time: int = 0
    choices_late: int = 0
    choices_dropped: int = 0
    lost_obs: int = 0
    lost_choices: int = 0
    delayed: int = 0
    rejected: int = 0
    joins: int = 0
    leaves: int = 0
    crashes: int = 0
    restarts: int = 0
    duplicates: int = 0
    per_robot: dict = field(default_factory=lambda: collections.defaultdict(collections.Counter))

    def count(self, name: str, robot: int | None = None) -> None:
        setattr(self, name, getattr(self, name) + 1)
        if robot is not None:
            self.per_robot[robot][name] += 1

    def totals(self) -> dict:
        return {k: v for k, v in vars(self).items() if k != "per_robot"}
