"""The policy contract: parameters, per-robot random streams, and the three policies.

A policy is three pure functions on arrays with a leading robot axis
(``state: (..., N, K)``), so one call serves one robot in its own process or a
batch of ten thousand:

    state  = initial_state(params, keys)
    choice = choose_task(params, state, stimulus, keys, tick)     # (..., N), -1 idle
    state  = learn(params, state, feedback)

``feedback`` is what the environment computes after the work (docs/model.md step 5):
for ``threshold`` the task each robot performed (-1 none), for ``automata`` the
task it was credited with and the reward (0/1). ``fixed`` never learns.

Imports: numpy, :mod:`environment.streams`, the two policy modules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from environment import streams
from environment.streams import Purpose
from robot import automata, threshold
from robot.errors import PolicyConfigError

ALGORITHMS = ("threshold", "automata", "fixed")
SELECTIONS = ("max", "random")


@dataclass(frozen=True)
class PolicyParams:
    algorithm: str = "threshold"
    selection: str = "max"
    n_tasks: int = 4
    theta_min: float = 1.0
    theta_max: float = 100.0
    steepness: float = 2.0
    sigma: float = 1.0
    learning_rate: float = 0.2

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise PolicyConfigError(
                f"'algorithm' must be one of {', '.join(ALGORITHMS)}: {self.algorithm!r}"
            )
        if self.selection not in SELECTIONS:
            raise PolicyConfigError(
                f"'selection' must be one of {', '.join(SELECTIONS)}: {self.selection!r}"
            )
        if self.n_tasks < 1:
            raise PolicyConfigError(f"'n_tasks' must be >= 1: {self.n_tasks}")
        if not (0 < self.theta_min <= self.theta_max < math.inf):
            raise PolicyConfigError(
                "'theta_min' and 'theta_max' need 0 < theta_min <= theta_max: "
                f"{self.theta_min}, {self.theta_max}"
            )
        if not (1 < self.steepness <= 16):
            raise PolicyConfigError(
                f"'steepness' (n of eq. 1) must be in (1, 16]: {self.steepness}"
            )
        if not (0 <= self.sigma < math.inf):
            raise PolicyConfigError(f"'sigma' must be >= 0: {self.sigma}")
        if not (0 < self.learning_rate < 1):
            raise PolicyConfigError(f"'learning_rate' must be in (0, 1): {self.learning_rate}")


@dataclass(frozen=True)
class RobotKeys:
    """The fixed part of every robot's random streams (see :mod:`environment.streams`)."""

    init: np.ndarray | None  # (..., N, K); None once the initial state is drawn
    select: np.ndarray  # (..., N)
    tie_break: np.ndarray | streams.DeferredKey  # (..., N, K), read only where rows tie

    @classmethod
    def make(cls, seed: int, robots, n_tasks: int, run=0) -> RobotKeys:
        """Keys for robot ids ``robots`` (N,); ``run`` scalar or (R,) adds a leading axis."""
        run = np.asarray(run, dtype=np.int64)
        per_robot = run[..., None] if run.ndim else run  # (R, 1): broadcasts against (N,)
        per_cell = run[..., None, None] if run.ndim else run  # (R, 1, 1) against (N, K)
        ids = np.asarray(robots, dtype=np.int64)
        cell = dict(robot=ids[:, None], task=np.arange(n_tasks))
        return cls(
            init=streams.stream_key(seed, per_cell, Purpose.THRESHOLD_INIT, **cell),
            select=streams.stream_key(seed, per_robot, Purpose.SELECT, robot=ids),
            tie_break=streams.stream_key(seed, per_cell, Purpose.TIE_BREAK, **cell),
        )


def initial_state(params: PolicyParams, keys: RobotKeys) -> np.ndarray:
    """Thresholds uniform in [theta_min, theta_max], or probabilities 1/K (eq. 8)."""
    if params.algorithm == "automata":
        shape = (keys.tie_break if keys.init is None else keys.init).shape
        return automata.initial_probabilities(shape, params.n_tasks)
    return threshold.initial_thresholds(keys.init, params.theta_min, params.theta_max)


def choose_task(
    params: PolicyParams, state: np.ndarray, stimulus: np.ndarray, keys: RobotKeys, tick: int
) -> np.ndarray:
    """Each robot's choice for this tick, (..., N) int64, -1 for idle."""
    if params.algorithm == "automata":
        scores, may_idle = state, False
    else:
        scores, may_idle = threshold.response(stimulus, state, params.steepness), True
    if params.selection == "max":
        return select_max(scores, keys.tie_break, tick, may_idle)
    return select_random(scores, keys.select, tick, may_idle)


def learn(
    params: PolicyParams, state: np.ndarray, task: np.ndarray, reward=None, out=None
) -> np.ndarray:
    """Apply the environment's feedback. ``task``: (..., N) performed (RTM) or credited (LA).

    ``out=state`` updates the state in place (the simulator does; a pure caller need not).
    """
    if params.algorithm == "threshold":
        return threshold.update_thresholds(
            state, task, params.sigma, params.theta_min, params.theta_max, out=out
        )
    if params.algorithm == "automata":
        return automata.update_probabilities(state, task, reward, params.learning_rate, out=out)
    return state  # fixed: Bonabeau's fixed thresholds never learn


def select_max(scores: np.ndarray, tie_key: np.ndarray, tick: int, may_idle: bool) -> np.ndarray:
    """The maximum principle: the highest score, ties broken uniformly at random.

    With ``may_idle``, a robot whose scores are all 0 idles (-1). The tie-break
    draws are made only for the rows that tie; being a pure function of the
    coordinates, they are the same draws a full computation would make.
    """
    if scores.size <= SMALL_CELLS:
        return _select_max_compact(scores, tie_key, tick, may_idle)
    n_tasks = scores.shape[-1]
    columns = [scores[..., j] for j in range(n_tasks)]  # K is small: slices beat axis=-1
    best = columns[0].copy()
    for column in columns[1:]:
        np.maximum(best, column, out=best)
    small = np.int8 if n_tasks < 127 else np.int64
    count = np.zeros(best.shape, dtype=small)
    choice = np.zeros(best.shape, dtype=small)  # the best task, where it is unique
    hit = np.empty(best.shape, dtype=bool)
    for j, column in enumerate(columns):
        np.equal(column, best, out=hit)
        count += hit
        if j:
            choice += np.multiply(hit, j, dtype=small)
    tied = count > 1
    positive = best > 0
    if may_idle:
        tied &= positive
    if tied.any():
        draw = streams.uniform(tie_key[tied], tick)
        at_best = np.stack([column[tied] == best[tied] for column in columns], axis=-1)
        choice[tied] = np.where(at_best, draw, -1.0).argmax(axis=-1)
    if may_idle:
        choice += 1
        choice *= positive
        choice -= 1
    return choice.astype(np.int64)


def select_random(scores: np.ndarray, key: np.ndarray, tick: int, may_idle: bool) -> np.ndarray:
    """The strictly random method: one U(0,1) draw, inversion of the cumulative scores.

    For RTM the scores are normalised by ``max(1, sum T)`` and the leftover mass
    is "do nothing" (-1); LA scores are a distribution and never idle. The
    normalisation scales the draw (``u * max(1, sum T)``) rather than dividing the
    K partial sums; the sums run over tasks in index order.
    """
    if scores.size <= SMALL_CELLS:
        return _select_random_compact(scores, key, tick, may_idle)
    n_tasks = scores.shape[-1]
    cumulative = [scores[..., 0]]
    for j in range(1, n_tasks):
        cumulative.append(cumulative[-1] + scores[..., j])
    u = streams.uniform(key, tick)
    if may_idle:
        u *= np.maximum(1.0, cumulative[-1])
    small = np.int8 if n_tasks < 127 else np.int64
    choice = np.zeros(u.shape, dtype=small)
    for partial in cumulative:
        choice += partial <= u
    if may_idle:  # past the last task: idle
        choice -= np.multiply(choice >= n_tasks, n_tasks + 1, dtype=small)
    else:
        np.minimum(choice, n_tasks - 1, out=choice)
    return choice.astype(np.int64)


# --- a few robots (one robot process: (1, K)) --------------------------------------------------
# The batch paths above loop over tasks with per-task slices, which pays off on large
# arrays; for a handful of cells the call count dominates, so these take fewer calls. The
# operations are exact (max, comparisons) or the same float operations in the same order,
# so both paths give the same bits (tests/unit/test_policy.py checks it).

SMALL_CELLS = 64


def _select_max_compact(scores, tie_key, tick, may_idle):
    best = scores.max(axis=-1)
    is_best = scores == best[..., None]
    choice = is_best.argmax(axis=-1)
    tied = is_best.sum(axis=-1) > 1
    positive = best > 0
    if may_idle:
        tied &= positive
    if tied.any():
        draw = streams.uniform(tie_key[tied], tick)
        choice[tied] = np.where(is_best[tied], draw, -1.0).argmax(axis=-1)
    if may_idle:
        choice = np.where(positive, choice, -1)
    return choice.astype(np.int64)


def _select_random_compact(scores, key, tick, may_idle):
    n_tasks = scores.shape[-1]
    cumulative = np.cumsum(scores, axis=-1)  # in task order, as the batch path adds them
    u = streams.uniform(key, tick)
    if may_idle:
        u *= np.maximum(1.0, cumulative[..., -1])
    choice = (cumulative <= u[..., None]).sum(axis=-1)
    if may_idle:
        return np.where(choice >= n_tasks, -1, choice).astype(np.int64)
    return np.minimum(choice, n_tasks - 1).astype(np.int64)
