"""Learning automata with the linear reward-inaction scheme L_R-I, eqs. 5-9. Pure numpy."""

from __future__ import annotations

import numpy as np

SMALL_CELLS = 64  # below this, the compact path (see robot.policy)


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
