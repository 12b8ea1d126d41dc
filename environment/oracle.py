"""The central reference allocator: perfect information, work-conserving (docs/model.md, "Ending and measures").

Not a robot: it sees the true loads and every robot's work rates. For unit work
it is optimal (``ceil(sum L0 / N)`` in static mode); for heterogeneous rates it
is a greedy reference, task by task in index order, each task taking its most
able free robots until its load is covered. Pure numpy.
"""

from __future__ import annotations

import numpy as np


def assign(loads: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """Choices (..., N) (-1 idle) covering as much of ``loads`` (..., K) as robots allow.

    ``rates``: (N, K) integer work rates (ones for unit work).
    """
    loads = np.asarray(loads, dtype=np.int64)
    n_robots, n_tasks = rates.shape
    choice = np.full(loads.shape[:-1] + (n_robots,), -1, dtype=np.int64)
    for j in range(n_tasks):
        order = np.argsort(-rates[:, j], kind="stable")
        rate = rates[order, j]
        free = choice[..., order] < 0
        contribution = np.where(free, rate, 0)
        before = np.cumsum(contribution, axis=-1) - contribution
        take = free & (rate > 0) & (before < loads[..., j : j + 1])
        taken = choice[..., order]
        taken[take] = j
        choice[..., order] = taken
    return choice
