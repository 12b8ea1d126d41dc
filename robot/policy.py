"""The policy contract, version 1 (docs/policies.md): what a policy is and what it is given.

A policy is a named :class:`Policy`: a parameter dataclass (frozen, typed
fields that all have defaults, validated in ``__post_init__``) and three pure
functions on arrays with a leading robot axis, so one call serves one robot in
its own process (N = 1) or a batch of ten thousand (``(..., N)``, with any
leading run axes):

    state  = initial_state(params, keys)                          # (..., N, K) float64
    choice = choose_task(params, state, stimulus, keys, tick)     # (..., N) int, -1 idle
    state  = learn(params, state, feedback)                       # (..., N, K) float64

``stimulus`` (..., N, K) is each robot's own noisy counts of the pending load
(eq. 11); ``feedback`` is the :class:`Feedback` the environment computed after
the work (docs/model.md step 5), the same for every policy. A policy draws
randomness only from ``keys`` (:class:`RobotKeys`, counter-based streams of
:mod:`swarm.environment.model.streams`), never from a global generator, and modifies none
of its arguments.

Imports: numpy and :mod:`swarm.environment.model.streams` only.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm.environment.model import streams
from swarm.environment.model.streams import Purpose
from swarm.robot.errors import PolicyConfigError, PolicyLoadError

CONTRACT_VERSION = 1
PREFERS = ("max", "min", "none")
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_.-]{0,63}$")
_FIELD = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,63}$")


class Feedback:
    """What each robot learns from a closed tick, (..., N) each; every policy gets all three.

    - ``performed``: the task the robot performed: it chose it, the task had
      load before the work and the robot can work it (eqs. 2-3); -1 none.
    - ``credited``: the task its counted choice was for (-1: idle, or no choice
      counted, as for a silent robot in the emulator).
    - ``reward``: 1 iff the robot's own perceived count of the credited task is
      positive and the robots on it did not exceed that count (eq. 10), else 0.

    ``performed`` is ``credited`` or -1; ``reward`` is 0 where ``credited`` is -1.
    The simulator may hand ``reward`` over as a function, computed (once) only if a
    policy reads it; to the policy it is an array like the others.
    """

    __slots__ = ("performed", "credited", "_reward")

    def __init__(self, performed, credited, reward) -> None:
        self.performed, self.credited, self._reward = performed, credited, reward

    @property
    def reward(self) -> np.ndarray:
        if callable(self._reward):
            self._reward = self._reward()
        return self._reward

    @classmethod
    def of(cls, performed, credited, reward) -> Feedback:
        return cls(
            np.asarray(performed, dtype=np.int64),
            np.asarray(credited, dtype=np.int64),
            np.asarray(reward, dtype=np.int8),
        )

    def __repr__(self) -> str:
        return f"Feedback(performed={self.performed!r}, credited={self.credited!r}, reward={self.reward!r})"


@dataclass(frozen=True)
class RobotKeys:
    """The fixed part of every robot's random streams: draw with the methods below.

    A draw is a pure function of (seed, run, purpose, robot, task, tick), so a
    robot process and a batch draw the same bits (docs/model.md, "Randomness").
    ``init`` is None once the initial state is drawn (the simulator lets it go).
    """

    init: streams.DeferredKey | None  # (..., N, K) THRESHOLD_INIT: the initial state's draws
    select: np.ndarray  # (..., N) SELECT: one uniform per robot and tick
    tie_break: np.ndarray | streams.DeferredKey  # (..., N, K), read only where rows tie
    policy: streams.DeferredKey  # (..., N, K) POLICY: the policy's own draws

    @classmethod
    def make(cls, seed: int, robots, n_tasks: int, run=0) -> RobotKeys:
        """Keys for robot ids ``robots`` (N,); ``run`` scalar or (R,) adds a leading axis."""
        run = np.asarray(run, dtype=np.int64)
        per_robot = run[..., None] if run.ndim else run  # (R, 1): broadcasts against (N,)
        per_cell = run[..., None, None] if run.ndim else run  # (R, 1, 1) against (N, K)
        ids = np.asarray(robots, dtype=np.int64)
        cell = dict(robot=ids[:, None], task=np.arange(n_tasks))

        def deferred(purpose: Purpose) -> streams.DeferredKey:
            return streams.DeferredKey(streams.fold_robot(seed, per_robot, purpose, ids), n_tasks)

        return cls(
            init=deferred(Purpose.THRESHOLD_INIT),
            select=streams.stream_key(seed, per_robot, Purpose.SELECT, robot=ids),
            tie_break=streams.stream_key(seed, per_cell, Purpose.TIE_BREAK, **cell),
            policy=deferred(Purpose.POLICY),
        )

    @property
    def shape(self) -> tuple[int, ...]:
        """(..., N, K): the shape of a state."""
        return self.policy.shape

    @property
    def n_tasks(self) -> int:
        return self.policy.n_tasks

    def initial_uniform(self, slot: int = 0) -> np.ndarray:
        """U[0, 1) per robot and task, (..., N, K), for the initial state (slot: which draw)."""
        if self.init is None:
            raise PolicyLoadError("the initial-state keys are spent: draw them in initial_state")
        return streams.uniform(np.asarray(self.init), slot)

    def select_uniform(self, tick: int) -> np.ndarray:
        """U[0, 1) per robot, (..., N): the selection draw of ``tick``."""
        return streams.uniform(self.select, tick)

    def policy_uniform(self, tick: int, task: int | None = None) -> np.ndarray:
        """U[0, 1) of the policy's own stream: per robot and task (..., N, K), or per
        robot (..., N) for one ``task`` (any index >= 0 serves as a further slot)."""
        if task is None:
            return streams.uniform(np.asarray(self.policy), tick)
        return streams.uniform(self.policy.task(task), tick)

    def without_init(self) -> RobotKeys:
        return dataclasses.replace(self, init=None)


@dataclass(frozen=True)
class Policy:
    """A task-selection policy: its name, parameters and the three functions of the contract.

    ``state_name`` names the state in the log (``/robot/<id>/state``), and
    ``prefers`` says which state value marks a robot's preferred task (the
    highest, the lowest, or ``none`` for a state that marks no preference).
    """

    name: str
    params: type
    initial_state: Callable[[Any, RobotKeys], np.ndarray]
    choose_task: Callable[[Any, np.ndarray, np.ndarray, RobotKeys, int], np.ndarray]
    learn: Callable[[Any, np.ndarray, Feedback], np.ndarray]
    summary: str = ""
    state_name: str = "state"
    prefers: str = "max"
    source: str = ""
    contract: int = CONTRACT_VERSION

    def __post_init__(self) -> None:
        problems = self.problems()
        if problems:
            raise PolicyLoadError(f"policy {self.name!r} does not keep the contract: {problems[0]}")

    def problems(self) -> list[str]:
        """What in this object breaks the contract (empty: nothing)."""
        out = []
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            out.append(
                f"'name' must be a letter then letters, digits, '_', '.' or '-': {self.name!r}"
            )
        if not (isinstance(self.params, type) and dataclasses.is_dataclass(self.params)):
            out.append(f"'params' must be a dataclass class: {self.params!r}")
        else:
            params = self.params.__dataclass_params__
            if not params.frozen:
                out.append(f"'params' ({self.params.__name__}) must be a frozen dataclass")
            no_default = [f.name for f in dataclasses.fields(self.params) if not _has_default(f)]
            if no_default:
                out.append(f"every parameter needs a default: {', '.join(no_default)}")
        for name in ("initial_state", "choose_task", "learn"):
            if not callable(getattr(self, name)):
                out.append(f"{name!r} must be a function")
        if not isinstance(self.state_name, str) or not _FIELD.match(self.state_name):
            out.append(f"'state_name' must be an identifier: {self.state_name!r}")
        if self.prefers not in PREFERS:
            out.append(f"'prefers' must be one of {', '.join(PREFERS)}: {self.prefers!r}")
        if self.contract != CONTRACT_VERSION:
            out.append(
                f"it was written for contract version {self.contract!r}; this swarm keeps "
                f"version {CONTRACT_VERSION}"
            )
        return out

    def defaults(self):
        """The parameters with every default."""
        return self.params()


def _has_default(f: dataclasses.Field) -> bool:
    return f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING


SELECTIONS = ("max", "random")


def check_selection(selection: str) -> None:
    """For parameter classes with a selection rule: ``max`` or ``random``."""
    if selection not in SELECTIONS:
        raise PolicyConfigError(
            f"'selection' must be one of {', '.join(SELECTIONS)}: {selection!r}"
        )
