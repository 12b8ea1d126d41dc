"""Response threshold model (Bonabeau et al.), eqs. 1-3, and its two policies. Pure numpy.

``threshold``: thresholds that learn (eqs. 2-3); ``fixed``: Bonabeau's fixed
thresholds, which never learn (a baseline). Both select by eq. 1's responses
with the max or the random rule (:mod:`swarm.robot.selection`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarm.robot.errors import PolicyConfigError
from swarm.robot.policy import Feedback, Policy, RobotKeys, check_selection
from swarm.robot.selection import TINY_CELLS, select

SMALL_CELLS = 64  # below this, the compact path (see swarm.robot.selection)
SOURCE_FIXED = (
    "E. Bonabeau, G. Theraulaz, J.-L. Deneubourg, 'Quantitative study of the fixed threshold "
    "model for the regulation of division of labour in insect societies', Proc. R. Soc. Lond. B "
    "263, 1565-1569, 1996"
)
SOURCE = (
    "G. Theraulaz, E. Bonabeau, J.-L. Deneubourg, 'Response threshold reinforcement and "
    "division of labour in insect societies', Proc. R. Soc. Lond. B 265, 327-332, 1998; as used "
    "by de Lope, Maravall, Quinonez, Robotics and Autonomous Systems, 2013 (eqs. 1-3)"
)


@dataclass(frozen=True)
class FixedParams:
    selection: str = field(default="max", metadata={"help": "selection rule: max or random"})
    theta_min: float = field(default=1.0, metadata={"help": "lowest threshold"})
    theta_max: float = field(default=100.0, metadata={"help": "highest threshold"})
    steepness: float = field(default=2.0, metadata={"help": "n of eq. 1, in (1, 16]"})

    def __post_init__(self) -> None:
        check_selection(self.selection)
        if not (0 < self.theta_min <= self.theta_max < math.inf):
            raise PolicyConfigError(
                "'theta_min' and 'theta_max' need 0 < theta_min <= theta_max: "
                f"{self.theta_min}, {self.theta_max}"
            )
        if not (1 < self.steepness <= 16):
            raise PolicyConfigError(
                f"'steepness' (n of eq. 1) must be in (1, 16]: {self.steepness}"
            )


@dataclass(frozen=True)
class ThresholdParams(FixedParams):
    sigma: float = field(default=1.0, metadata={"help": "learning step of eqs. 2-3, >= 0"})

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (0 <= self.sigma < math.inf):
            raise PolicyConfigError(f"'sigma' must be >= 0: {self.sigma}")


def initial_state(params: FixedParams, keys: RobotKeys) -> np.ndarray:
    """Thresholds uniform in [theta_min, theta_max], each robot from its own stream."""
    theta = keys.initial_uniform()
    theta *= params.theta_max - params.theta_min
    theta += params.theta_min
    return theta


def choose_task(params: FixedParams, state, stimulus, keys: RobotKeys, tick: int) -> np.ndarray:
    """Eq. 1's responses, by the max or the random rule; a robot that perceives no load idles."""
    scores = response(stimulus, state, params.steepness)
    return select(params.selection, scores, keys, tick, may_idle=True)


def learn(params: ThresholdParams, state: np.ndarray, feedback: Feedback) -> np.ndarray:
    """Eqs. 2-3 on the task performed."""
    return update_thresholds(
        state, feedback.performed, params.sigma, params.theta_min, params.theta_max
    )


def keep(params, state: np.ndarray, feedback: Feedback) -> np.ndarray:
    """Fixed thresholds: nothing is learnt."""
    return state


def response(stimulus: np.ndarray, thresholds: np.ndarray, steepness: float) -> np.ndarray:
    """T = s^n / (s^n + theta^n) (eq. 1); 0 where s = 0."""
    if steepness == 2.0:
        s_n, theta_n = stimulus * stimulus, thresholds * thresholds
    else:
        s_n, theta_n = np.power(stimulus, steepness), np.power(thresholds, steepness)
    theta_n += s_n
    s_n /= theta_n
    return s_n


def update_thresholds(
    thresholds: np.ndarray,
    performed: np.ndarray,
    sigma: float,
    theta_min: float,
    theta_max: float,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """theta -= sigma for the task performed, += sigma for every other (eqs. 2-3), clipped.

    ``performed``: (..., N) task index, -1 when the robot performed nothing. The
    result keeps the memory layout of ``thresholds``; ``out=thresholds`` updates
    in place.
    """
    n_tasks = thresholds.shape[-1]
    performed = np.asarray(performed)
    if thresholds.size <= TINY_CELLS and performed.shape == thresholds.shape[:-1]:
        # one robot, in Python floats: the same additions and clipping (max, then min: as
        # np.clip, NaN included), without a numpy call per step (swarm.robot.selection)
        lo, hi = float(theta_min), float(theta_max)
        down, up = -float(sigma), float(sigma)
        rows = thresholds.reshape(-1, n_tasks).tolist()
        done = [
            [min(max(t + (down if j == p else up), lo), hi) for j, t in enumerate(row)]
            for row, p in zip(rows, performed.reshape(-1).tolist(), strict=True)
        ]
        result = np.array(done, dtype=np.float64).reshape(thresholds.shape)
        if out is None:
            return result
        out[...] = result
        return out
    if thresholds.size <= SMALL_CELLS:  # one robot: fewer calls, the same steps (+-sigma)
        step = np.where(performed[..., None] == np.arange(n_tasks), -sigma, sigma)
        updated = np.add(thresholds, step, out=out)
        return np.clip(updated, theta_min, theta_max, out=updated)
    small = performed.astype(np.int8 if n_tasks < 127 else np.int64, copy=False)
    if out is None:
        out = np.empty_like(thresholds, dtype=np.float64)
    hit, step = np.empty(small.shape, dtype=bool), np.empty(small.shape)
    for j in range(n_tasks):
        # sigma - 2 sigma is exactly -sigma: the step is +-sigma, as np.where would give
        np.equal(small, j, out=hit)
        np.multiply(hit, -2.0 * sigma, out=step)
        step += sigma
        np.add(thresholds[..., j], step, out=out[..., j])
    return np.clip(out, theta_min, theta_max, out=out)


THRESHOLD = Policy(
    name="threshold",
    params=ThresholdParams,
    initial_state=initial_state,
    choose_task=choose_task,
    learn=learn,
    summary="Response Threshold Model: eq. 1 responses, thresholds learnt (eqs. 2-3)",
    state_name="thresholds",
    prefers="min",
    source=SOURCE,
)
FIXED = Policy(
    name="fixed",
    params=FixedParams,
    initial_state=initial_state,
    choose_task=choose_task,
    learn=keep,
    summary="fixed response thresholds that never learn (Bonabeau's model, a baseline)",
    state_name="thresholds",
    prefers="min",
    source=SOURCE_FIXED,
)
