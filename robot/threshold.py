"""Response threshold model (Bonabeau et al.), eqs. 1-3. Pure numpy."""

from __future__ import annotations

import numpy as np

from environment import streams

SMALL_CELLS = 64  # below this, the compact path (see robot.policy)


def initial_thresholds(init_key: np.ndarray, theta_min: float, theta_max: float) -> np.ndarray:
    """theta uniform in [theta_min, theta_max] from each robot's own stream."""
    theta = streams.uniform(init_key, 0)
    theta *= theta_max - theta_min
    theta += theta_min
    return theta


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
