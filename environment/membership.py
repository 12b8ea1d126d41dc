"""Who is in an emulated run: the members now, every robot that ever joined, and the killed.

Pure bookkeeping, no Zenoh: the environment node tells it of hellos, leaves and
injected crashes, and asks it who is to be sent an observation this tick.
"""

from __future__ import annotations

import numpy as np

from environment.errors import RobotRefused


class Membership:
    def __init__(self) -> None:
        self.members: dict[int, dict] = {}  # id -> hello info, while a member
        self.joined: dict[int, dict] = {}  # every robot that ever joined: the `robots` metadata
        self.killed: set[int] = set()  # crashed by injection: never admitted again
        self.refused: dict[int, str] = {}  # robots that cannot run the run's policy: id -> why

    def __contains__(self, robot: int) -> bool:
        return robot in self.members

    def __len__(self) -> int:
        return len(self.members)

    def ids(self) -> np.ndarray:
        """The members' ids, sorted (the order of every per-robot array of a tick)."""
        return np.array(sorted(self.members), dtype=np.int64)

    def admit(self, robot: int, info: dict) -> bool:
        """Make ``robot`` a member; False if it is one already or was killed."""
        if robot in self.killed or robot in self.members:
            return False
        self.joined[robot] = self.members[robot] = info
        return True

    def remove(self, robot: int) -> bool:
        """``robot`` is no longer a member (it left); False if it was not one."""
        return self.members.pop(robot, None) is not None

    def kill(self, robot: int) -> None:
        self.killed.add(robot)
        self.remove(robot)

    def refuse(self, robot: int, detail: dict) -> str:
        """``robot`` says it cannot run the run's policy (and leaves); returns its reason."""
        why = str(detail.get("error", "no reason given"))[:500]
        self.refused[robot] = why
        return why

    def check_refusals(self) -> None:
        """RobotRefused once a robot that joined, said it cannot run the policy, has left: the
        run is not the one asked for. A report alone is not believed (anyone may send one)."""
        for robot, why in self.refused.items():
            if robot in self.joined and robot not in self.members:
                raise RobotRefused(
                    f"robot {robot} cannot run the run's policy ({why}); install the policy's "
                    "package where that robot runs, or choose another --algorithm"
                )
