"""Two policies that do not learn preferences: an ant-inspired binary-feedback rule, and a
baseline that picks a task in proportion to its perceived load. Pure numpy.

``ant`` (after Cornejo, Dornhaus, Lynch, Nagpal, "Task Allocation in Ant
Colonies", DISC 2014): a robot stays on its task while the binary feedback
(eq. 10's reward: load left and the crowd on it within the count it perceives)
says there is work for it; a robot told its task is in surplus leaves with a
small probability; one whose task shows no load left leaves at once; a robot
with no task joins one in deficit (perceived load > 0), with probability in
proportion to that load (``join = load``) or uniformly among them (``uniform``,
the paper's choice). Its state marks the task a robot is on: 1 (told there is
work), 0.5 (told the task is in surplus), 0 elsewhere (a row of zeros: on none).

``proportional``: no state, no learning; each tick a robot takes task j with
probability ``s_j / sum_k s_k`` of its own perceived counts, and idles when it
perceives no load at all.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarm.robot.errors import PolicyConfigError
from swarm.robot.policy import Feedback, Policy, RobotKeys

ON, SURPLUS = 1.0, 0.5
JOINS = ("load", "uniform")
SOURCE_ANT = (
    "A. Cornejo, A. Dornhaus, N. Lynch, R. Nagpal, 'Task Allocation in Ant Colonies', "
    "DISC 2014, LNCS 8784, pp. 46-60, Springer (a simplified reading of its binary-feedback rule)"
)


@dataclass(frozen=True)
class AntParams:
    leave: float = field(
        default=0.1, metadata={"help": "probability per tick of leaving a task in surplus, [0, 1]"}
    )
    join: str = field(
        default="load", metadata={"help": "join a task in deficit: by its load, or uniform"}
    )

    def __post_init__(self) -> None:
        if not (0 <= self.leave <= 1):
            raise PolicyConfigError(f"'leave' must be a probability in [0, 1]: {self.leave}")
        if self.join not in JOINS:
            raise PolicyConfigError(f"'join' must be one of {', '.join(JOINS)}: {self.join!r}")


@dataclass(frozen=True)
class ProportionalParams:
    """No parameters."""


def no_state(params, keys: RobotKeys) -> np.ndarray:
    """A row of zeros: on no task (ant), or no state at all (proportional)."""
    return np.zeros(keys.shape)


def ant_choose(params: AntParams, state, stimulus, keys: RobotKeys, tick: int) -> np.ndarray:
    """Stay while there is work, leave a surplus task with probability ``leave``, else join."""
    n_tasks = state.shape[-1]
    on = state.max(axis=-1)  # ON, SURPLUS, or 0: on no task
    task = state.argmax(axis=-1)
    load_there = np.take_along_axis(stimulus, task[..., None], axis=-1)[..., 0] > 0
    stays = (on > 0) & load_there
    told_surplus = stays & (on == SURPLUS)
    if told_surplus.any():
        stays &= ~(told_surplus & (keys.policy_uniform(tick, 0) < params.leave))
    weights = stimulus if params.join == "load" else (stimulus > 0).astype(np.float64)
    joined = by_weight(weights, keys.select_uniform(tick), n_tasks)
    return np.where(stays, task, joined)


def ant_learn(params: AntParams, state, feedback: Feedback) -> np.ndarray:
    """On the credited task: ON if the reward says there is work, SURPLUS if not."""
    n_tasks = state.shape[-1]
    credited = np.asarray(feedback.credited)
    mark = np.where(np.asarray(feedback.reward) > 0, ON, SURPLUS)
    return np.where(credited[..., None] == np.arange(n_tasks), mark[..., None], 0.0)


def proportional_choose(params, state, stimulus, keys: RobotKeys, tick: int) -> np.ndarray:
    """Task j with probability s_j / sum s; idle where nothing is perceived."""
    return by_weight(stimulus, keys.select_uniform(tick), stimulus.shape[-1])


def keep(params, state, feedback: Feedback) -> np.ndarray:
    return state


def by_weight(weights: np.ndarray, u: np.ndarray, n_tasks: int) -> np.ndarray:
    """Sample task j with probability w_j / sum w by inversion of one uniform ``u``; -1 where
    every weight is 0. The partial sums run over tasks in index order, so a robot's choice
    does not depend on the memory layout or on the other rows (one robot equals its batch row).
    """
    cumulative = [weights[..., 0]]
    for j in range(1, n_tasks):
        cumulative.append(cumulative[-1] + weights[..., j])
    total = cumulative[-1]
    target = u * total
    choice = np.zeros(target.shape, dtype=np.int64)
    last = np.full(target.shape, -1, dtype=np.int64)  # the last task with weight: the cap
    for j, partial in enumerate(cumulative):
        choice += partial <= target
        last = np.where(weights[..., j] > 0, j, last)
    return np.where(total > 0, np.minimum(choice, last), -1)


ANT = Policy(
    name="ant",
    params=AntParams,
    initial_state=no_state,
    choose_task=ant_choose,
    learn=ant_learn,
    summary="ant-inspired binary feedback: stay while needed, leave a surplus task with "
    "small probability, join a task in deficit",
    state_name="commitment",
    prefers="max",
    source=SOURCE_ANT,
)
PROPORTIONAL = Policy(
    name="proportional",
    params=ProportionalParams,
    initial_state=no_state,
    choose_task=proportional_choose,
    learn=keep,
    summary="no learning: a task with probability proportional to its perceived load",
    state_name="state",
    prefers="none",
    source="a baseline (no source): proportional allocation of robots to perceived demand",
)
