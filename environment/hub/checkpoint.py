"""Checkpoints of an emulated run, so that a dead environment host does not lose the run.

At the close of a tick, at least every ``EVERY_S``, the environment writes a
``/checkpoint`` record into its log and flushes it to the file: everything
needed to go on from the next tick. The arrivals need no state (they are a
pure function of the seed and the tick, ``swarm.environment.model.streams``).

| field | what |
|---|---|
| ``tick`` | the last closed tick; the resumed run's first tick is ``tick + 1`` |
| ``loads`` | the true loads after that tick's work |
| ``counters``, ``per_robot`` | the message counters so far |
| ``feedback`` | each member's feedback for that tick, which its next observation carries |
| ``sent`` | the observation row each member was sent for that tick (an LA late choice) |
| ``states`` | each robot's last acknowledged state: the tick and the state of its last counted choice |
| ``members`` | the robots in the run at that tick |
| ``commitments`` | each robot's commitment (task, the tick it was decided on, that row), its newest accepted observation, and the commitments still to take effect (``swarm.environment.model.commitments``) |
| ``lagged`` | with an observation lag L: the rows and feedback sent at the last L-1 ticks, still to go out |
| ``crashed``, ``returning`` | the crash schedule's victims still out, and those to come back |
| ``joined``, ``timeline``, ``killed`` | the membership so far (swarm.environment.hub.membership) |

``swarm up --resume LOG`` starts a new environment on the same endpoint that
restores this, writes a new log *segment* of the same run
(``<run>.r1.mcap``, ``.r2``, ...; metadata ``segment``, ``resumed_tick``),
waits for the checkpoint's members to come back (they say hello again) and
gives each, in its welcome, the state it had acknowledged: it carries on
exactly from there, so a lockstep run resumed is still the simulator's. Ticks
after the checkpoint in the dead segment were never acknowledged as a whole
and are read as not having happened (``swarm.orchestrator.analysis.runlog``).

Pure: no Zenoh, no clock (the caller says when).
"""

from __future__ import annotations

import numpy as np

from swarm.environment.log import segments
from swarm.environment.model import feedback as fb_
from swarm.environment.model.commitments import Commitment

TOPIC = segments.CHECKPOINT
EVERY_S = 0.5  # flushed with the record: at least every second is the contract


def snapshot(node) -> dict:
    """The checkpoint of ``node`` (an EnvironmentNode) after the close of its tick."""
    m = node.membership
    sent = {}
    for robot in m.members:
        got = node.sent.get(node.tick, robot)
        if got is not None:
            sent[str(robot)] = got[0]
    commits = node.commits
    lagged = {}  # the sent (row, feedback) of the ticks whose observation is still to go
    for t in range(node.tick - node.timing.obs_lag + 1, node.tick + 1):
        got = {r: node.sent.get(t, r) for r in range(node.expected)}
        lagged[str(t)] = {str(r): [v[0], list(v[1])] for r, v in got.items() if v is not None}
    return {
        "tick": node.tick,
        "loads": node.loads.tolist(),
        "counters": node.counters.totals(),
        "per_robot": {str(r): dict(c) for r, c in node.counters.per_robot.items()},
        "feedback": {str(r): list(fb) for r, fb in node.feedback.items()},
        "sent": sent,
        "states": {str(r): {"tick": t, "state": s} for r, (t, s) in node.acked.items()},
        "members": sorted(m.members),
        "commitments": {
            "current": {str(r): [x.task, x.seen, x.row] for r, x in commits.current.items()},
            "newest": {str(r): t for r, t in commits.newest.items()},
            "pending": {
                str(t): {str(r): [x.task, x.seen, x.row] for r, x in due.items()}
                for t, due in commits.pending.items()
            },
        },
        "lagged": lagged,
        "crashed": {str(i): list(v) for i, v in node.crashed.items()},
        "returning": sorted(m.returning),
        "joined": {
            str(r): {k: v for k, v in i.items() if k != "nonce"} for r, i in m.joined.items()
        },
        "timeline": {str(r): events for r, events in m.timeline.items()},
        "killed": sorted(m.killed),
    }


def restore(node, ckpt: dict) -> list[int]:
    """Put ``node`` where the checkpoint left its run; returns the members to wait for."""
    node.tick = int(ckpt["tick"])
    node.loads = np.asarray(ckpt["loads"], dtype=np.int64)
    for name, value in ckpt["counters"].items():
        if hasattr(node.counters, name) and name != "per_robot":
            setattr(node.counters, name, int(value))
    for robot, counts in ckpt["per_robot"].items():
        node.counters.per_robot[int(robot)].update({k: int(v) for k, v in counts.items()})
    node.feedback = {int(r): tuple(int(x) for x in fb) for r, fb in ckpt["feedback"].items()}
    node.sent.open(node.tick)
    for robot, row in ckpt["sent"].items():
        fb = node.feedback.get(int(robot), fb_.NONE)
        node.sent.put(node.tick, int(robot), [float(x) for x in row], fb)
    for t, rows in ckpt.get("lagged", {}).items():  # with an observation lag
        node.sent.open(int(t))
        for robot, (row, fb) in rows.items():
            node.sent.put(int(t), int(robot), [float(x) for x in row], tuple(int(x) for x in fb))
    commits = ckpt.get("commitments", {})

    def commitment(v):
        return Commitment(int(v[0]), int(v[1]), [float(x) for x in v[2]])

    node.commits.current = {int(r): commitment(v) for r, v in commits.get("current", {}).items()}
    node.commits.newest = {int(r): int(t) for r, t in commits.get("newest", {}).items()}
    node.commits.pending = {
        int(t): {int(r): commitment(v) for r, v in due.items()}
        for t, due in commits.get("pending", {}).items()
    }
    node.crashed = {int(i): [int(r) for r in v] for i, v in ckpt.get("crashed", {}).items()}
    for t in range(node.tick + 1):  # the link chains (bursts) where they were at that tick
        node.injection.open(t)
    node.acked = {int(r): (int(v["tick"]), list(v["state"])) for r, v in ckpt["states"].items()}
    m = node.membership
    m.killed = {int(r) for r in ckpt["killed"]}
    m.returning = {int(r) for r in ckpt.get("returning", [])}
    m.timeline = {int(r): list(events) for r, events in ckpt["timeline"].items()}
    # who joined stays known (the 'robots' metadata); their nonces were never logged, so a
    # robot comes back with a hello like any other
    m.joined = {int(r): {**info, "nonce": -1} for r, info in ckpt["joined"].items()}
    return [int(r) for r in ckpt["members"]]


def restore_for(node, robot: int) -> dict | None:
    """What a robot admitted after a resume is given back in its welcome: the tick and
    state of its last acknowledged choice (None if it has none)."""
    acked = node.acked.get(robot) if node.resumed else None
    if acked is None:
        return None
    return {"tick": acked[0], "state": acked[1]}


def validate(ckpt: object, n_tasks: int, n_robots: int) -> dict:
    """``ckpt`` if it is a checkpoint this run can resume from; ValueError saying why not."""
    if not isinstance(ckpt, dict):
        raise ValueError("the checkpoint is not an object")
    need = ("tick", "loads", "counters", "per_robot", "feedback", "sent", "states", "members")
    missing = [k for k in need + ("joined", "timeline", "killed") if k not in ckpt]
    if missing:
        raise ValueError(f"the checkpoint lacks {', '.join(missing)}")
    if not isinstance(ckpt["tick"], int) or ckpt["tick"] < 0:
        raise ValueError(f"the checkpoint's tick is not a tick: {ckpt['tick']!r:.40}")
    loads = ckpt["loads"]
    if not (isinstance(loads, list) and len(loads) == n_tasks and all(isinstance(x, int) and x >= 0 for x in loads)):  # fmt: skip
        raise ValueError("the checkpoint's loads do not fit this run")
    if not all(isinstance(r, int) and 0 <= r < n_robots for r in ckpt["members"]):
        raise ValueError("the checkpoint's members are not ids of this run")
    return ckpt
