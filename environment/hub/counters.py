"""The message counters of a run: totals, and per robot. Pure bookkeeping, no Zenoh.

Which choice counts for which tick is the commitments' (swarm.environment.model.commitments).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field


@dataclass
class Counters:
    obs_sent: int = 0
    choices_in_time: int = 0
    choices_late: int = 0
    choices_dropped: int = 0
    obs_superseded: int = 0  # observations a robot passed over for a newer one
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

    def state(self) -> dict:
        """For a checkpoint: the totals, and per robot."""
        per_robot = {str(r): dict(c) for r, c in self.per_robot.items()}
        return {"counters": self.totals(), "per_robot": per_robot}

    def restore(self, ckpt: dict) -> None:
        for name, value in ckpt["counters"].items():
            if hasattr(self, name) and name != "per_robot":
                setattr(self, name, int(value))
        for robot, counts in ckpt["per_robot"].items():
            self.per_robot[int(robot)].update({k: int(v) for k, v in counts.items()})
