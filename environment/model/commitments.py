"""Which task each robot works on, tick by tick: its commitment (``swarm.environment.model.timing``).

A choice that counts becomes the robot's commitment ``act_lag`` ticks after it
arrived, and the robot works on it until a choice decided on a newer
observation replaces it (``on_silence = "persist"``), or only in that tick
(``"idle"``); a commitment decided on an observation older than
``max_staleness`` ticks turns into idling. A choice decided on an older
observation than the robot's newest accepted one is superseded, never counted;
no choice is refused for its age alone. Pure bookkeeping; the same rules as the
simulator's (``orchestrator/sim/pipeline.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from swarm.environment.model.timing import Timing


@dataclass
class Commitment:
    task: int
    seen: int  # the tick of the observation it was decided on
    row: list[float]  # that observation: what an LA reward judges


@dataclass
class Commitments:
    timing: Timing = field(default_factory=Timing)
    current: dict[int, Commitment] = field(default_factory=dict)
    newest: dict[int, int] = field(default_factory=dict)  # robot -> newest observation accepted
    pending: dict[int, dict[int, Commitment]] = field(default_factory=dict)  # effect tick -> ...
    expected: set[int] = field(default_factory=set)  # lockstep: robots still to answer the tick

    def check(self, robot: int, seen: int, tick: int) -> tuple[str, str | None]:
        """("", None) for a choice that may count; ("superseded", why) for one decided on an
        older observation than the robot's newest; ("future_tick", why) for an impossible one."""
        if seen > tick:
            return "future_tick", f"choice for future tick {seen} (open tick is {tick})"
        newest = self.newest.get(robot, -1)
        if seen <= newest:
            return "superseded", f"decided on tick {seen}, older than its newest ({newest})"
        return "", None

    def offer(self, robot: int, seen: int, task: int, row: list[float], tick: int) -> int:
        """Accept the choice: it becomes the commitment at tick + act_lag; returns that tick."""
        self.newest[robot] = seen
        effect = tick + self.timing.act_lag
        self.pending.setdefault(effect, {})[robot] = Commitment(task, seen, row)
        if seen == tick - self.timing.obs_lag:  # its answer to this tick's observation
            self.expected.discard(robot)
        return effect

    def close(self, tick: int, members) -> tuple[dict[int, int], set[int], dict[int, int]]:
        """(task each member works on at ``tick``, the members whose commitment is fresh this
        tick, the staleness in ticks of each one's work)."""
        fresh = set()
        for robot, commitment in self.pending.pop(tick, {}).items():
            if robot in members:
                self.current[robot] = commitment
                fresh.add(robot)
        working, staleness = {}, {}
        k = self.timing.max_staleness
        for robot in members:
            c = self.current.get(robot)
            if c is None or (self.timing.on_silence == "idle" and robot not in fresh):
                continue
            if k is not None and tick - c.seen > k:
                continue
            working[robot] = c.task
            staleness[robot] = tick - c.seen
        return working, fresh, staleness

    def await_answers(self, robots: set[int]) -> None:
        """Lockstep: the tick waits for these robots' answers to its observation."""
        self.expected = set(robots)

    def unanswered(self, robot: int) -> None:
        """``robot``'s answer to the tick's observation will not come (it was lost)."""
        self.expected.discard(robot)

    def forget(self, robot: int) -> None:
        """A robot left or crashed: no commitment, nothing pending, nothing awaited."""
        self.current.pop(robot, None)
        self.newest.pop(robot, None)
        self.expected.discard(robot)
        for due in self.pending.values():
            due.pop(robot, None)

    @property
    def complete(self) -> bool:
        return not self.expected
