"""Learning automata with the linear reward-inaction scheme L_R-I, eqs. 5-9. Pure numpy."""

from __future__ import annotations

import numpy as np


def initial_probabilities(shape: tuple[int, ...], n_tasks: int) -> np.ndarray:
    """The indifference position p = 1/K (eq. 8)."""
    return np.full(shape, 1.0 / n_tasks)


def update_probabilities(
    probabilities: np.ndarray, task: np.ndarray, reward: np.ndarray, learning_rate: float
) -> np.ndarray:
    """On reward, p_i += lam (1 - p_i) for the chosen task, p_j -= lam p_j for the rest.

    Eqs. 5-6; on penalty (``reward == 0``) nothing changes (inaction). Rows stay
    on the simplex: (1 - lam) + lam = 1.
    """
    rate = learning_rate * (np.asarray(reward, dtype=np.float64) * (task >= 0))
    rate = rate[..., None]
    mask = task[..., None] == np.arange(probabilities.shape[-1])
    return probabilities * (1.0 - rate) + np.where(mask, rate, 0.0)
