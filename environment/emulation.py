"""The emulator's own settings: timing mode, injected faults, crash schedule. Pure data.

The model's configuration (world, policy, seed) travels beside these as a plain
dict, so the environment never imports the robot package: it forwards the
policy parameters to the robots it welcomes.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field

import numpy as np

from environment import streams
from environment.errors import ConfigError
from environment.streams import Purpose

_CRASH = re.compile(r"^\s*(\d+)\s*@\s*(\d+)\s*$")


@dataclass(frozen=True)
class Crash:
    """Kill ``count`` robots at the start of tick ``tick``."""

    count: int
    tick: int

    @classmethod
    def parse(cls, text: str) -> Crash:
        match = _CRASH.match(text)
        if match is None:
            raise ConfigError(f"'crash' must be K@T (kill K robots at tick T), e.g. 3@50: {text!r}")
        return cls(int(match[1]), int(match[2]))


@dataclass(frozen=True)
class Emulation:
    lockstep: bool = False
    tick_ms: float = 20.0  # asynchronous mode: the environment's own clock
    timeout_ms: float = 1000.0  # lockstep: a silent robot counts as idle after this
    loss: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    crashes: tuple[Crash, ...] = field(default_factory=tuple)
    join_timeout_s: float = 60.0
    lease_ms: int | None = None  # Zenoh lease: how soon a dead link is seen (default 10 s)
    pki_dir: str | None = None  # a secure run: mutual TLS and access control (environment.pki)

    def __post_init__(self) -> None:
        if not 0 <= self.loss < 1:
            raise ConfigError(f"'loss' must be a probability in [0, 1): {self.loss}")
        if not 0.1 <= self.tick_ms <= 60_000:
            raise ConfigError(f"'tick_ms' must be in [0.1, 60000]: {self.tick_ms}")
        if not 1 <= self.timeout_ms <= 600_000:
            raise ConfigError(f"'timeout_ms' must be in [1, 600000]: {self.timeout_ms}")
        if self.delay_ms < 0 or self.jitter_ms < 0:
            raise ConfigError(
                f"'delay_ms' needs MEAN[,JITTER] >= 0: {self.delay_ms}, {self.jitter_ms}"
            )
        if self.lease_ms is not None and not 100 <= self.lease_ms <= 600_000:
            raise ConfigError(f"'lease_ms' must be in [100, 600000]: {self.lease_ms}")
        if self.join_timeout_s <= 0:
            raise ConfigError(f"'join_timeout_s' must be > 0: {self.join_timeout_s}")
        object.__setattr__(
            self, "crashes", tuple(c if isinstance(c, Crash) else Crash(**c) for c in self.crashes)
        )

    def faults(self) -> dict:
        """What each robot needs to inject its own faults."""
        return {"loss": self.loss, "delay_ms": self.delay_ms, "jitter_ms": self.jitter_ms}

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> Emulation:
        return cls(**data)


def crash_victims(seed: int, tick: int, count: int, alive: list[int]) -> list[int]:
    """``count`` of the ``alive`` robot ids, chosen by the seed (the lowest CRASH draws)."""
    if count <= 0 or not alive:
        return []
    ids = np.asarray(sorted(alive))
    draw = streams.uniform(streams.stream_key(seed, 0, Purpose.CRASH, robot=ids), tick)
    return sorted(int(i) for i in ids[np.argsort(draw, kind="stable")[:count]])
