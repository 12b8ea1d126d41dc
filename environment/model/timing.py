"""How stale a robot's information may be, and what it does meanwhile: the lag model and
commitments, shared by the simulator and the environment process.

- A robot's counted choice is its **commitment**: the environment applies it at
  every tick until a newer one replaces it (``on_silence = "persist"``, the
  default), so delay makes decisions stale but never makes a robot idle;
  ``"idle"`` makes a robot idle in every tick no fresh choice of its counts for
  (the per-tick reading of the paper, and of a robot that stops when it hears
  nothing). A robot with no commitment yet idles either way.
- ``max_staleness`` K: a commitment based on an observation older than K ticks
  turns into idling (None: never).
- ``obs_lag`` L: at tick t a robot decides on the observation of tick t - L (the
  message that reaches it was sent L ticks ago, with the feedback of tick
  t - L - 1); ``act_lag`` A: the choice takes effect at tick t + A. In ticks,
  in the simulator and in a lockstep emulation alike; an asynchronous run gets
  its staleness from real delays instead.

Pure data; no clock, no bus.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from swarm.environment.errors import ConfigError

ON_SILENCE = ("persist", "idle")
MAX_LAG = 1000


@dataclass(frozen=True)
class Timing:
    obs_lag: int = 0
    act_lag: int = 0
    on_silence: str = "persist"
    max_staleness: int | None = None

    def __post_init__(self) -> None:
        for name in ("obs_lag", "act_lag"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_LAG:
                raise ConfigError(
                    f"'{name}' must be an integer of ticks in [0, {MAX_LAG}]: {value!r}"
                )
        if self.on_silence not in ON_SILENCE:
            raise ConfigError(
                f"'on_silence' must be one of {', '.join(ON_SILENCE)}: {self.on_silence!r}"
            )
        if self.max_staleness is not None and not (
            isinstance(self.max_staleness, int) and self.max_staleness >= 0
        ):
            raise ConfigError(f"'max_staleness' must be an integer >= 0: {self.max_staleness!r}")

    @property
    def lagged(self) -> bool:
        return bool(self.obs_lag or self.act_lag)

    @property
    def default(self) -> bool:
        return self == Timing()

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> Timing:
        return cls(**data)
