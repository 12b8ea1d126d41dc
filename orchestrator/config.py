"""The run configuration shared by `swarm sim` and `swarm up`: one frozen, validated record."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from environment.errors import ConfigError
from environment.world import WorldParams
from robot.policy import PolicyParams

ALGORITHMS = ("threshold", "automata", "fixed", "oracle")
MAX_ROBOTS = 1_000_000


@dataclass(frozen=True)
class RunConfig:
    """Everything that determines a run's trajectory, given its seed."""

    world: WorldParams = field(default_factory=WorldParams)
    policy: PolicyParams = field(default_factory=PolicyParams)
    algorithm: str = "threshold"  # policy.algorithm, or "oracle"
    robots: int = 30
    runs: int = 1
    seed: int = 0
    work_rates: tuple[tuple[int, ...], ...] | None = None  # rows cycled over robots

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ConfigError(
                f"'algorithm' must be one of {', '.join(ALGORITHMS)}: {self.algorithm!r}"
            )
        if not 1 <= self.robots <= MAX_ROBOTS:
            raise ConfigError(f"'robots' must be in [1, {MAX_ROBOTS}]: {self.robots}")
        if self.runs < 1:
            raise ConfigError(f"'runs' must be >= 1: {self.runs}")
        if not 0 <= self.seed < 2**63:
            raise ConfigError(f"'seed' must be in [0, 2**63): {self.seed}")
        if self.policy.n_tasks != self.world.n_tasks:
            raise ConfigError(
                f"the policy has {self.policy.n_tasks} tasks but 'loads' has {self.world.n_tasks}"
            )
        if self.work_rates is not None:
            rows = tuple(tuple(int(x) for x in row) for row in self.work_rates)
            if not rows or any(len(r) != self.world.n_tasks for r in rows):
                raise ConfigError(
                    f"'work_rates' rows need {self.world.n_tasks} values each (one per task): {rows}"
                )
            if any(x < 0 for r in rows for x in r):
                raise ConfigError(f"'work_rates' must be integers >= 0: {rows}")
            object.__setattr__(self, "work_rates", rows)

    def rates(self) -> np.ndarray | None:
        """The (N, K) work-rate matrix, or None for homogeneous unit work."""
        if self.work_rates is None:
            return None
        rows = np.asarray(self.work_rates, dtype=np.int64)
        return rows[np.arange(self.robots) % len(rows)]

    def with_(self, **changes) -> RunConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> RunConfig:
        data = dict(data)
        world = WorldParams(**data.pop("world"))
        policy = PolicyParams(**data.pop("policy"))
        return cls(world=world, policy=policy, **data)
