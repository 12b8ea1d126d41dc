"""The central reference allocator: perfect information, work-conserving (docs/model.md, "Ending and measures").

Not a robot: it sees the true loads and every robot's work rates. For unit work
it is optimal (``ceil(sum L0 / N)`` in static mode); for heterogeneous rates it
is a greedy reference, task by task in index order, each task taking its most
able free robots until its load is covered. Pure numpy.
"""

from __future__ import annotations

import numpy as np


def assign(
    loads: np.ndarray,
    rates: np.ndarray,
    available: np.ndarray | None = None,
    fixed: np.ndarray | None = None,
) -> np.ndarray:
    """Choices (..., N) (-1 idle) covering as much of ``loads`` (..., K) as robots allow.

    ``rates``: (N, K) integer work rates (ones for unit work). ``available`` (..., N):
    the robots it may assign this tick (a fault-aware optimum: the robots that work this
    tick, orchestrator.sim.batch); all when None. ``fixed`` (..., N): the tasks the others
    keep working on (their last assignment, -1 none); they idle when None.
    """
    loads = np.asarray(loads, dtype=np.int64)
    n_robots, n_tasks = rates.shape
    choice = np.full(loads.shape[:-1] + (n_robots,), -1, dtype=np.int64)
    if available is not None:
        choice[~available] = -2  # taken by nothing: marked unfree, and idle at the end
        if fixed is not None:
            keep = ~available & (fixed >= 0)
            choice[keep] = fixed[keep]
            for j in range(n_tasks):  # their work comes off the loads before any assignment
                loads = loads.copy() if j == 0 else loads
                loads[..., j] -= ((choice == j) * rates[:, j]).sum(axis=-1)
    for j in range(n_tasks):
        order = np.argsort(-rates[:, j], kind="stable")
        rate = rates[order, j]
        free = choice[..., order] == -1  # -2: not available this tick
        contribution = np.where(free, rate, 0)
        before = np.cumsum(contribution, axis=-1) - contribution
        take = free & (rate > 0) & (before < loads[..., j : j + 1])
        taken = choice[..., order]
        taken[take] = j
        choice[..., order] = taken
    if available is not None:
        choice[choice == -2] = -1
    return choice
