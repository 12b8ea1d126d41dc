"""Learning automata: L_R-I (eqs. 5-9, the paper's), L_R-P and L_R-epsilon-P. Pure numpy.

Each robot holds a probability per task (rows on the simplex) and selects by
them with the max or the random rule; the environment's reward (eq. 10) on the
credited task moves them. The three schemes differ on a penalty: L_R-I does
nothing (inaction), L_R-P moves away from the task as far as a reward moves
toward it, L_R-epsilon-P by a small fraction epsilon of that.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarm.robot.errors import PolicyConfigError
from swarm.robot.policy import Feedback, Policy, RobotKeys, check_selection
from swarm.robot.selection import TINY_CELLS, select

SMALL_CELLS = 64  # below this, the compact path (see swarm.robot.selection)
SOURCE_LRI = "de Lope, Maravall, Quinonez, Robotics and Autonomous Systems, 2013, eqs. 5-10"
SOURCE_LRP = (
    "K. S. Narendra, M. A. L. Thathachar, Learning Automata: An Introduction, Prentice Hall, "
    "1989 (the linear reward-penalty schemes L_R-P and L_R-epsilon-P)"
)


@dataclass(frozen=True)
class AutomataParams:
    selection: str = field(default="max", metadata={"help": "selection rule: max or random"})
    learning_rate: float = field(
        default=0.2, metadata={"help": "reward step lambda of eqs. 5-6, in (0, 1)"}
    )

    def __post_init__(self) -> None:
        check_selection(self.selection)
        if not (0 < self.learning_rate < 1):
            raise PolicyConfigError(f"'learning_rate' must be in (0, 1): {self.learning_rate}")

    def penalty_rate(self) -> float:
        return 0.0  # inaction


@dataclass(frozen=True)
class RewardPenaltyParams(AutomataParams):
    def penalty_rate(self) -> float:
        return self.learning_rate  # L_R-P: the penalty step equals the reward step


@dataclass(frozen=True)
class EpsilonPenaltyParams(AutomataParams):
    epsilon: float = field(
        default=0.1, metadata={"help": "penalty step as a fraction of the reward step, in (0, 1)"}
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (0 < self.epsilon < 1):
            raise PolicyConfigError(f"'epsilon' must be in (0, 1): {self.epsilon}")

    def penalty_rate(self) -> float:
        return self.epsilon * self.learning_rate


def initial_state(params: AutomataParams, keys: RobotKeys) -> np.ndarray:
    """The indifference position p = 1/K (eq. 8); no draw."""
    return initial_probabilities(keys.shape, keys.n_tasks)


def choose_task(params: AutomataParams, state, stimulus, keys: RobotKeys, tick: int):
    """By the probabilities alone: the max rule takes the highest, the random rule samples them."""
    return select(params.selection, state, keys, tick, may_idle=False)


def learn_inaction(params: AutomataParams, state, feedback: Feedback) -> np.ndarray:
    """L_R-I (eqs. 5-6): move toward the credited task on a reward, nothing on a penalty."""
    return update_probabilities(state, feedback.credited, feedback.reward, params.learning_rate)


def learn_penalty(params: AutomataParams, state, feedback: Feedback) -> np.ndarray:
    """L_R-P / L_R-epsilon-P: a reward as L_R-I, a penalty moves away from the credited task."""
    return update_reward_penalty(
        state, feedback.credited, feedback.reward, params.learning_rate, params.penalty_rate()
    )


def initial_probabilities(shape: tuple[int, ...], n_tasks: int) -> np.ndarray:
    """The indifference position p = 1/K (eq. 8)."""
    return np.full(shape, 1.0 / n_tasks)


def update_probabilities(
    probabilities: np.ndarray,
    task: np.ndarray,
    reward: np.ndarray,
    learning_rate: float,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """On reward, p_i += lam (1 - p_i) for the chosen task, p_j -= lam p_j for the rest.

    Eqs. 5-6; on penalty (``reward == 0``) nothing changes (inaction). Rows stay
    on the simplex: (1 - lam) + lam = 1. The result keeps the layout of
    ``probabilities``; ``out=probabilities`` updates in place.
    """
    n_tasks = probabilities.shape[-1]
    task = np.asarray(task)
    reward = np.asarray(reward)
    if probabilities.size <= TINY_CELLS and task.shape == reward.shape == probabilities.shape[:-1]:
        return _update_tiny(probabilities, task, reward, float(learning_rate), out)
    rate = learning_rate * (np.asarray(reward, dtype=np.float64) * (task >= 0))
    keep = 1.0 - rate
    if probabilities.size <= SMALL_CELLS:  # one robot: fewer calls, the same operations
        mask = task[..., None] == np.arange(n_tasks)
        kept = np.multiply(probabilities, keep[..., None], out=out)
        kept += np.multiply(mask, rate[..., None])
        return kept
    small = task.astype(np.int8 if n_tasks < 127 else np.int64, copy=False)
    if out is None:
        out = np.empty_like(probabilities, dtype=np.float64)
    for j in range(n_tasks):
        column = np.multiply(probabilities[..., j], keep, out=out[..., j])
        column += np.multiply(small == j, rate)  # rate or +0.0: as np.where(mask, rate, 0)
    return out


def _update_tiny(probabilities, task, reward, learning_rate: float, out):
    """update_probabilities for one robot, in Python floats: the same products and sums in
    the same order (the bool mask and reward as 0.0/1.0 factors, as numpy casts them)."""
    n_tasks = probabilities.shape[-1]
    rows = probabilities.reshape(-1, n_tasks).tolist()
    done = []
    for row, t, r in zip(rows, task.reshape(-1).tolist(), reward.reshape(-1).tolist(), strict=True):
        rate = learning_rate * (float(r) * (1.0 if t >= 0 else 0.0))
        keep = 1.0 - rate
        done.append([p * keep + (1.0 if j == t else 0.0) * rate for j, p in enumerate(row)])
    result = np.array(done, dtype=np.float64).reshape(probabilities.shape)
    if out is None:
        return result
    out[...] = result
    return out


def update_reward_penalty(
    probabilities: np.ndarray,
    task: np.ndarray,
    reward: np.ndarray,
    reward_rate: float,
    penalty_rate: float,
) -> np.ndarray:
    """The linear reward-penalty scheme, for the chosen task i and every other k:

    reward:  p_i += a (1 - p_i),          p_k -= a p_k
    penalty: p_i -= b p_i,                p_k += b / (K - 1) - b p_k

    computed as ``p (1 - rate) + add`` per cell, which keeps rows on the simplex
    ((1 - rate) + rate = 1). ``task`` -1 (idle) changes nothing, nor does a
    penalty when K = 1 (there is nowhere else to go).
    """
    n_tasks = probabilities.shape[-1]
    task = np.asarray(task)
    reward = np.asarray(reward, dtype=np.float64)
    acted = task >= 0
    b = penalty_rate if n_tasks > 1 else 0.0
    rate = (reward_rate * reward + b * (1.0 - reward)) * acted  # (..., N)
    spread = (b / max(1, n_tasks - 1)) * (1.0 - reward) * acted  # to each other task
    chosen = task[..., None] == np.arange(n_tasks)
    add = np.where(chosen, (reward_rate * reward * acted)[..., None], spread[..., None])
    kept = probabilities * (1.0 - rate)[..., None]
    kept += add
    return kept


AUTOMATA = Policy(
    name="automata",
    params=AutomataParams,
    initial_state=initial_state,
    choose_task=choose_task,
    learn=learn_inaction,
    summary="learning automaton L_R-I, the paper's (a penalty changes nothing)",
    state_name="probabilities",
    prefers="max",
    source=SOURCE_LRI,
)
LRP = Policy(
    name="lrp",
    params=RewardPenaltyParams,
    initial_state=initial_state,
    choose_task=choose_task,
    learn=learn_penalty,
    summary="learning automaton L_R-P: a penalty moves away as far as a reward moves toward",
    state_name="probabilities",
    prefers="max",
    source=SOURCE_LRP,
)
LREP = Policy(
    name="lrep",
    params=EpsilonPenaltyParams,
    initial_state=initial_state,
    choose_task=choose_task,
    learn=learn_penalty,
    summary="learning automaton L_R-epsilon-P: a penalty moves away by epsilon of a reward",
    state_name="probabilities",
    prefers="max",
    source=SOURCE_LRP,
)
