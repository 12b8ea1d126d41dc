"""An epsilon-greedy policy for swarm: each robot keeps an estimate of how often each task
rewards it, takes the best task with load, and now and then explores another.

The worked example of swarm's policy contract (docs/policies.md): a frozen parameter
dataclass with defaults, validated; three pure functions on arrays with a leading robot
axis; randomness only from the keys given; the feedback's credited task and reward.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarm.robot.errors import PolicyConfigError
from swarm.robot.policy import Feedback, Policy, RobotKeys
from swarm.robot.selection import select


@dataclass(frozen=True)
class GreedyParams:
    epsilon: float = field(
        default=0.05, metadata={"help": "probability per tick of exploring a random task with load"}
    )
    step: float = field(
        default=0.3, metadata={"help": "weight of the newest reward in a task's estimate, (0, 1]"}
    )

    def __post_init__(self) -> None:
        if not 0 <= self.epsilon <= 1:
            raise PolicyConfigError(f"'epsilon' must be a probability in [0, 1]: {self.epsilon}")
        if not 0 < self.step <= 1:
            raise PolicyConfigError(f"'step' must be in (0, 1]: {self.step}")


def initial_state(params: GreedyParams, keys: RobotKeys) -> np.ndarray:
    """An estimate of 0.5 for every task: neither hopeful nor hopeless. (..., N, K) float64."""
    return np.full(keys.shape, 0.5)


def choose_task(
    params: GreedyParams, state: np.ndarray, stimulus: np.ndarray, keys: RobotKeys, tick: int
) -> np.ndarray:
    """The task with load of the best estimate (ties at random), or, with probability epsilon,
    a task with load picked uniformly; idle when no task shows load."""
    has_load = stimulus > 0
    scores = np.where(has_load, 1.0 + state, 0.0)  # 0: never chosen; the max rule idles on all 0
    greedy = select("max", scores, keys, tick, may_idle=True)
    explore = keys.policy_uniform(tick, 0) < params.epsilon  # the policy's own stream, slot 0
    loaded = has_load.sum(axis=-1)
    pick = np.minimum((keys.policy_uniform(tick, 1) * loaded).astype(np.int64), loaded - 1)
    rank = np.cumsum(has_load, axis=-1) - 1  # the rank of each loaded task among them
    wander = np.argmax(has_load & (rank == pick[..., None]), axis=-1)
    return np.where(explore & (loaded > 0), wander, greedy)


def learn(params: GreedyParams, state: np.ndarray, feedback: Feedback) -> np.ndarray:
    """Move the credited task's estimate toward its reward (0 or 1); the rest stay."""
    credited = feedback.credited[..., None] == np.arange(state.shape[-1])
    target = feedback.reward.astype(np.float64)[..., None]
    return np.where(credited, state + params.step * (target - state), state)


POLICY = Policy(
    name="egreedy",
    params=GreedyParams,
    initial_state=initial_state,
    choose_task=choose_task,
    learn=learn,
    summary="epsilon-greedy on each task's reward estimate (an outside policy, the worked example)",
    state_name="estimates",
    prefers="max",
    source="R. S. Sutton, A. G. Barto, Reinforcement Learning: An Introduction, 2nd ed., 2018, ch. 2",
)
