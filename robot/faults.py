"""Seeded fault injection on the robot's side of the link: loss and delivery delay.

Every decision is a pure function of (seed, robot, tick, purpose), so the truth
of what was injected can be recomputed afterwards; the node also reports each
injected fault to the environment for the log. Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from environment import streams
from environment.streams import Purpose


@dataclass(frozen=True)
class FaultParams:
    loss: float = 0.0  # probability that an observation, or a choice, is lost
    delay_ms: float = 0.0  # mean delivery delay of each message
    jitter_ms: float = 0.0  # delay uniform in [mean - jitter, mean + jitter], floored at 0

    def __post_init__(self) -> None:
        if not 0 <= self.loss < 1:
            raise ValueError(f"'loss' must be a probability in [0, 1): {self.loss}")
        for name in ("delay_ms", "jitter_ms"):
            value = getattr(self, name)
            if not 0 <= value <= 3_600_000:
                raise ValueError(f"{name!r} must be in [0, 3600000] ms: {value}")

    @classmethod
    def from_dict(cls, data: dict) -> FaultParams:
        """From a welcome's ``faults`` map; ValueError or TypeError for anything unusable."""
        if not isinstance(data, dict):
            raise TypeError(f"faults must be a map: {data!r:.60}")
        return cls(**{k: float(data.get(k, 0.0)) for k in ("loss", "delay_ms", "jitter_ms")})


class Injector:
    """The faults one robot injects on its own link."""

    def __init__(self, params: FaultParams, seed: int, robot: int) -> None:
        self.params = params
        ids = np.array([robot])
        self._keys = {
            p: streams.stream_key(seed, 0, p, robot=ids)
            for p in (Purpose.LOSS_OBS, Purpose.LOSS_CHOICE, Purpose.DELAY)
        }

    def _draw(self, purpose: Purpose, tick: int) -> float:
        return float(streams.uniform(self._keys[purpose], tick)[0])

    def lose_obs(self, tick: int) -> bool:
        return self.params.loss > 0 and self._draw(Purpose.LOSS_OBS, tick) < self.params.loss

    def lose_choice(self, tick: int) -> bool:
        return self.params.loss > 0 and self._draw(Purpose.LOSS_CHOICE, tick) < self.params.loss

    def delay_ms(self, tick: int, outbound: bool) -> float:
        """The delay of the observation (inbound) or the choice (outbound) of ``tick``."""
        p = self.params
        if p.delay_ms <= 0 and p.jitter_ms <= 0:
            return 0.0
        # one draw per tick and direction: two halves of the same 53-bit uniform
        u = self._draw(Purpose.DELAY, 2 * tick + int(outbound))
        return max(0.0, p.delay_ms + p.jitter_ms * (2.0 * u - 1.0))
