"""Who is in an emulated run: the members now, every robot that ever joined, and the killed.

Pure bookkeeping, no Zenoh. The environment controls membership: only ids
``0 .. capacity-1`` that hold a liveliness token are admitted, one process per
id (a robot process is known by the random ``nonce`` of its hello); a second
claimant of a member's id is refused, never swapped in.
"""

from __future__ import annotations

import numpy as np

from environment.errors import RobotRefused

JOINED, AGAIN = "joined", "again"  # admit(): a new member; the member itself, saying hello again


class Membership:
    def __init__(self, capacity: int) -> None:
        self.capacity = capacity  # the run's robots: ids 0 .. capacity-1
        self.members: dict[int, dict] = {}  # id -> hello info, while a member
        self.joined: dict[int, dict] = {}  # every robot that ever joined: the `robots` metadata
        self.killed: set[int] = set()  # crashed by injection: not admitted (until revived)
        self.returning: set[int] = set()  # ... to be revived by the schedule (K@T+D)
        self.waiting: dict[int, tuple[int, dict]] = {}  # id -> (nonce, info) of its new process
        self.revived: set[int] = set()  # back by the schedule, its new process not yet joined
        # hellos of valid ids whose token is not seen yet: (hello, first seen, how many)
        self.tokenless: dict[int, tuple[object, float, int]] = {}
        self.tokens: set[int] = set()  # ids whose liveliness token is alive
        self.refused: dict[int, str] = {}  # robots that cannot run the run's policy: id -> why

    def __contains__(self, robot: int) -> bool:
        return robot in self.members

    def __len__(self) -> int:
        return len(self.members)

    def ids(self) -> np.ndarray:
        """The members' ids, sorted (the order of every per-robot array of a tick)."""
        return np.array(sorted(self.members), dtype=np.int64)

    def valid(self, robot: int) -> bool:
        return 0 <= robot < self.capacity

    def token(self, robot: int, alive: bool) -> None:
        if not self.valid(robot):
            return
        if alive:
            self.tokens.add(robot)
        else:
            self.tokens.discard(robot)

    def admit(self, robot: int, nonce: int, info: dict) -> tuple[str, str | None]:
        """(JOINED or AGAIN, None) when ``robot``'s process ``nonce`` is (now) a member; else
        (fault code, the reason it is refused)."""
        if not self.valid(robot):
            return "unknown_id", f"robot {robot} is not in this run (ids 0..{self.capacity - 1})"
        if robot in self.returning:  # its new process, early: admitted when the schedule says
            self.waiting[robot] = (nonce, info)
            return "not_yet", f"robot {robot} comes back later in the run's fault schedule"
        if robot in self.killed:
            return "killed", f"robot {robot} was crashed by the run's fault schedule"
        member = self.members.get(robot)
        if member is not None:
            if member["nonce"] == nonce:
                return AGAIN, None
            return "id_taken", (
                f"robot id {robot} is taken by pid {member['pid']} on {member['host']}; "
                "give each host its own --ids"
            )
        if robot not in self.tokens:
            return "no_token", f"robot {robot} holds no liveliness token"
        self.joined[robot] = self.members[robot] = {**info, "nonce": nonce}
        return JOINED, None

    def hold(self, robot: int, hello, now_s: float) -> None:
        """A hello from an id whose token has not been seen: its token may be on its way (the
        two travel apart), so it waits a while rather than being refused."""
        _, since, count = self.tokenless.get(robot, (hello, now_s, 0))
        self.tokenless[robot] = (hello, since, count + 1)

    def held(self, robot: int):
        """The newest hello waiting for ``robot``'s token, now that it came (None if none)."""
        entry = self.tokenless.pop(robot, None)
        return None if entry is None else entry[0]

    def expire(self, now_s: float, grace_s: float) -> list[tuple[int, int]]:
        """(robot, hellos) of the ids whose token never came within ``grace_s``: ghosts."""
        gone = [r for r, (_, since, _) in self.tokenless.items() if now_s - since >= grace_s]
        return [(r, self.tokenless.pop(r)[2]) for r in gone]

    def is_member(self, robot: int, nonce: int) -> bool:
        """``robot`` is a member and this message comes from its admitted process."""
        member = self.members.get(robot)
        return member is not None and member["nonce"] == nonce

    def record(self) -> dict[int, dict]:
        """Every robot that joined: host, pid, version, join tick (its nonce stays private)."""
        return {r: {k: v for k, v in i.items() if k != "nonce"} for r, i in self.joined.items()}

    def remove(self, robot: int) -> bool:
        """``robot`` is no longer a member (it left); False if it was not one."""
        return self.members.pop(robot, None) is not None

    def kill(self, robot: int, returning: bool = False) -> None:
        self.killed.add(robot)
        if returning:
            self.returning.add(robot)
        self.remove(robot)

    def revive(self, robot: int) -> tuple[int, dict] | None:
        """The schedule brings ``robot`` back: admissible again; (nonce, info) of its new
        process if that has said hello already (admitted now), else None."""
        self.killed.discard(robot)
        self.returning.discard(robot)
        waiting = self.waiting.pop(robot, None)
        if waiting is None or robot not in self.tokens:
            self.revived.add(robot)  # its hello, when it comes, is a restart
            return None
        nonce, info = waiting
        self.joined[robot] = self.members[robot] = {**info, "nonce": nonce}
        return waiting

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
