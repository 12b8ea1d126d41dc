"""Response threshold model (Bonabeau et al.), eqs. 1-3. Pure numpy."""

from __future__ import annotations

import numpy as np

from environment import streams


def initial_thresholds(init_key: np.ndarray, theta_min: float, theta_max: float) -> np.ndarray:
    """theta uniform in [theta_min, theta_max] from each robot's own stream."""
    return theta_min + (theta_max - theta_min) * streams.uniform(init_key, 0)


def response(stimulus: np.ndarray, thresholds: np.ndarray, steepness: float) -> np.ndarray:
    """T = s^n / (s^n + theta^n) (eq. 1); 0 where s = 0."""
    if steepness == 2.0:
        s_n, theta_n = stimulus * stimulus, thresholds * thresholds
    else:
        s_n, theta_n = np.power(stimulus, steepness), np.power(thresholds, steepness)
    return s_n / (s_n + theta_n)


def update_thresholds(
    thresholds: np.ndarray, performed: np.ndarray, sigma: float, theta_min: float, theta_max: float
) -> np.ndarray:
    """theta -= sigma for the task performed, += sigma for every other (eqs. 2-3), clipped.

    ``performed``: (..., N) task index, -1 when the robot performed nothing.
    """
    mask = performed[..., None] == np.arange(thresholds.shape[-1])
    step = np.where(mask, -sigma, sigma)
    return np.clip(thresholds + step, theta_min, theta_max)
