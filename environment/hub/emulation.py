"""The emulator's own settings: timing mode, link delay and duplication, membership. Pure data.

The faults both backends share (loss, partitions, crashes and restarts) are part
of the run's configuration (``swarm.environment.model.faults``); what only a network of real
processes has is here: asynchronous ticks, delivery delay, duplicated messages.
The model's configuration travels beside these as a plain dict, so the
environment never imports the robot package.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from swarm.environment.errors import ConfigError


@dataclass(frozen=True)
class Emulation:
    lockstep: bool = False
    tick_ms: float = 20.0  # asynchronous mode: the environment's own clock
    timeout_ms: float = 1000.0  # lockstep: a silent robot counts as idle after this
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate: float = 0.0  # probability that a message is delivered twice
    join_timeout_s: float = 60.0
    lease_ms: int | None = None  # Zenoh lease: how soon a dead link is seen (default 10 s)
    pki_dir: str | None = (
        None  # a secure run: mutual TLS and access control (swarm.environment.security.pki)
    )

    def __post_init__(self) -> None:
        if not 0.1 <= self.tick_ms <= 60_000:
            raise ConfigError(f"'tick_ms' must be in [0.1, 60000]: {self.tick_ms}")
        if not 1 <= self.timeout_ms <= 600_000:
            raise ConfigError(f"'timeout_ms' must be in [1, 600000]: {self.timeout_ms}")
        if self.delay_ms < 0 or self.jitter_ms < 0:
            raise ConfigError(
                f"'delay_ms' needs MEAN[,JITTER] >= 0: {self.delay_ms}, {self.jitter_ms}"
            )
        if not 0 <= self.duplicate < 1:
            raise ConfigError(f"'duplicate' must be a probability in [0, 1): {self.duplicate}")
        if self.lease_ms is not None and not 100 <= self.lease_ms <= 600_000:
            raise ConfigError(f"'lease_ms' must be in [100, 600000]: {self.lease_ms}")
        if self.join_timeout_s <= 0:
            raise ConfigError(f"'join_timeout_s' must be > 0: {self.join_timeout_s}")

    def injection(self) -> dict:
        """What each robot needs to inject on its own link: delay and duplicated choices."""
        return {"delay_ms": self.delay_ms, "jitter_ms": self.jitter_ms, "duplicate": self.duplicate}

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> Emulation:
        data = {k: v for k, v in data.items() if k not in ("loss", "crashes")}  # older logs
        return cls(**data)
