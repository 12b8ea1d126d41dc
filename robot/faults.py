"""Seeded fault injection on the robot's side of the link: delivery delay and duplicated choices.

Loss, partitions and crashes are the environment's to inject (it owns the
schedule both backends share, ``swarm.environment.model.faults``); a robot delays what it
receives and sends, and may send a choice twice. Every decision is a pure
function of (seed, robot, tick, purpose), so what was injected can be
recomputed afterwards. Pure numpy.
"""

from __future__ import annotations

import numpy as np

from swarm.environment.model import streams
from swarm.environment.model.streams import Purpose


class Injector:
    """The faults one robot injects on its own link, as its welcome's ``injection`` says
    (``params``: ``delay_ms``, ``jitter_ms``, ``duplicate``, checked there:
    swarm.environment.wire.terms.InjectionTerms)."""

    def __init__(self, params, seed: int, robot: int) -> None:
        self.params = params
        ids = np.array([robot])
        self._keys = {
            p: streams.stream_key(seed, 0, p, robot=ids) for p in (Purpose.DELAY, Purpose.DUPLICATE)
        }

    def _draw(self, purpose: Purpose, tick: int) -> float:
        return float(streams.uniform(self._keys[purpose], tick)[0])

    def duplicate_choice(self, tick: int) -> bool:
        p = self.params.duplicate
        return p > 0 and self._draw(Purpose.DUPLICATE, 2 * tick + 1) < p

    def delay_ms(self, tick: int, outbound: bool) -> float:
        """The delay of the observation (inbound) or the choice (outbound) of ``tick``."""
        p = self.params
        if p.delay_ms <= 0 and p.jitter_ms <= 0:
            return 0.0
        # one draw per tick and direction: two halves of the same 53-bit uniform
        u = self._draw(Purpose.DELAY, 2 * tick + int(outbound))
        return max(0.0, p.delay_ms + p.jitter_ms * (2.0 * u - 1.0))


LOSS_SILENCE = 1000  # ticks: far beyond any loss run a model of loss would draw


def silence(model) -> int:
    """The longest run of ticks the fault schedule ``model`` (its ``loss`` and
    ``partitions``, each ``start`` to ``end``: a welcome's checked ``faults``) may send
    this robot nothing, plus one: an observation further ahead than that is forged or
    garbled (and, believed, would make the robot ignore every real one until the forged
    tick)."""
    gap = 1 + (LOSS_SILENCE if model.loss else 0)
    for part in model.partitions:
        gap += part.end - part.start
    return min(gap, 10**6)
