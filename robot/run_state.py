"""What a robot process knows of the one run it is in: made fresh when it starts and at every
``reset`` (a standing swarm's next run, joined as a robot new to it), so nothing of one run
leaks into the next.

Standard library, numpy and the robot's own pieces; no bus.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass, field

import numpy as np

from swarm.environment.wire.schema import Limits
from swarm.environment.wire.terms import Terms
from swarm.robot.delay_queue import DelayQueue
from swarm.robot.faults import Injector
from swarm.robot.gate import Gate
from swarm.robot.policy import RobotKeys
from swarm.robot.registry import PolicySpec
from swarm.robot.restart_state import StateFile


def new_nonce() -> int:
    return secrets.randbits(63)  # this incarnation, in every message it sends


@dataclass(eq=False)
class RunState:
    join_deadline: float  # when it gives up waiting for a welcome (monotonic seconds)
    nonce: int = field(default_factory=new_nonce)
    rejoining: bool = False  # lost and back: saying hello again until welcomed
    resetting: bool = False  # a standing swarm's run ended: join the next one
    next_hello: float = 0.0
    limits: Limits = field(default_factory=Limits)  # the task count is known once welcomed
    gate: Gate = field(default_factory=Gate)  # which observations it believes
    held: DelayQueue = field(default_factory=DelayQueue)  # messages delayed by injection
    last_tick: int = -1  # the newest observation it answered
    # observations due to be answered, taken in one go: it answers the newest (newest first)
    ready: list = field(default_factory=list)
    passed_over: int = 0  # observations it learned from but did not answer (a newer waited)
    learned: int = -1  # the newest feedback tick it learned from
    # once welcomed: the run's terms and what it runs them with
    terms: Terms | None = None
    spec: PolicySpec | None = None
    keys: RobotKeys | None = None
    state: np.ndarray | None = None  # (1, K): its policy state
    faults: Injector | None = None  # the faults it injects on its own link
    kept: StateFile | None = None  # where it keeps its state for a crash restart

    @property
    def params(self):
        """The policy's parameters, once welcomed (None before)."""
        return None if self.spec is None else self.spec.params
