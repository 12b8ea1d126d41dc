"""How stale the work of a run was: the age of the decisions robots worked on, from /world.

Each /world record of a run with commitments carries ``staleness_hist``
(``[[age, robots], ...]``: how many robots worked that tick on a decision
whose observation was ``age`` ticks old) and ``persisted`` (how many worked on
a commitment no fresh choice renewed that tick). Over the run's ticks up to
its makespan that gives the distribution of the work's staleness, in
robot-ticks, and two shares of the work: done on *stale* decisions (older than
the freshest the run's lag model allows, ``obs_lag + act_lag``; 0 in an
asynchronous run, where every tick of age is delay), and done on *persisted*
commitments. Logs without these fields (before commitments) give None.
"""

from __future__ import annotations

import numpy as np

from swarm.orchestrator.analysis.runlog import RunLog


def work_staleness(run: RunLog, ticks: int) -> dict | None:
    """The staleness of the work of the first ``ticks`` ticks of ``run`` (None: not logged)."""
    worlds = run.world[:ticks]
    if not worlds or any("staleness_hist" not in w for w in worlds):
        return None
    counts: dict[int, int] = {}
    persisted = 0
    for w in worlds:
        for age, robots in w["staleness_hist"]:
            counts[int(age)] = counts.get(int(age), 0) + int(robots)
        persisted += int(w.get("persisted", 0))
    timing = run.config.timing
    floor = timing.obs_lag + timing.act_lag
    hist = sorted(counts.items())
    total = sum(n for _, n in hist)
    if total == 0:
        return {"hist": [], "robot_ticks": 0, "floor": floor, "mean": None, "p50": None,
                "p90": None, "max": None, "stale_share": None, "persisted_share": None}  # fmt: skip
    ages = np.array([a for a, _ in hist])
    weights = np.array([n for _, n in hist])
    cum = np.cumsum(weights) / total
    return {
        "hist": [[int(a), int(n)] for a, n in hist],
        "robot_ticks": int(total),
        "floor": floor,
        "mean": float(np.average(ages, weights=weights)),
        "p50": int(ages[np.searchsorted(cum, 0.5)]),
        "p90": int(ages[np.searchsorted(cum, 0.9)]),
        "max": int(ages[-1]),
        "stale_share": float(weights[ages > floor].sum() / total),
        "persisted_share": float(persisted / total),
    }
