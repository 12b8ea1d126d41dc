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

from swarm.environment.log import segments

TOPIC = segments.CHECKPOINT
EVERY_S = 0.5  # flushed with the record: at least every second is the contract


def snapshot(tick: int, ledger, counters, membership, faults) -> dict:
    """The checkpoint after the close of ``tick``: the merge of each part's ``state()``
    (the hub's books, counters, membership, fault duties)."""
    return {
        "tick": tick,
        **ledger.state(tick, membership.members),
        **counters.state(),
        **membership.state(),
        **faults.state(),
    }


def restore(ckpt: dict, ledger, counters, membership, faults) -> tuple[int, list[int]]:
    """Each part back where the checkpoint left the run; (its tick, the members to wait for)."""
    tick = int(ckpt["tick"])
    ledger.restore(tick, ckpt)
    counters.restore(ckpt)
    faults.restore(tick, ckpt)
    return tick, membership.restore(ckpt)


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
