"""Checkpoints: what the environment writes is what a resumed one restores, through JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm.environment.hub import checkpoint
from swarm.environment.hub.counters import Counters
from swarm.environment.hub.fault_duties import FaultDuties
from swarm.environment.hub.ledger import Ledger
from swarm.environment.hub.membership import Membership
from swarm.environment.hub.roster import Roster
from swarm.environment.log import segments
from swarm.environment.model.commitments import Commitment
from swarm.environment.model.faults import FaultModel
from swarm.environment.model.injection import Injection
from swarm.environment.model.timing import Timing


class _Hub:
    """The parts of a hub a checkpoint merges (no bus: the roster only keeps its books)."""

    def __init__(self, robots: int = 4, timing: Timing | None = None) -> None:
        timing = timing or Timing()
        world = {"loads": [0, 0], "noise": 0.0, "arrivals": None, "arrival_decay": 1.0}
        config = {"world": {**world, "max_ticks": 100}, "seed": 0, "robots": robots}
        self.tick = -1
        self.ledger = Ledger(config, timing)
        self.counters, self.membership = Counters(), Membership(robots, "1.0")
        injection = Injection(FaultModel(), 0, robots)
        self.faults = FaultDuties(injection, 0, timing, self.membership, *(None,) * 4)
        self.roster = Roster(self.membership, *(None,) * 5, dict, "fresh")

    def parts(self):
        return self.ledger, self.counters, self.membership, self.faults

    def snapshot(self) -> dict:
        return json.loads(json.dumps(checkpoint.snapshot(self.tick, *self.parts())))


def test_a_checkpoint_restores_the_run_where_it_was():
    hub = _Hub()
    for robot in (0, 1, 2):
        hub.membership.token(robot, True)
        info = {"pid": 10 + robot, "host": "h", "version": "1.0", "joined_tick": 0}
        hub.membership.admit(robot, 100 + robot, info)
    hub.membership.kill(2, tick=3)
    hub.tick, hub.ledger.loads = 7, np.array([5, 9])
    hub.counters.count("choices_in_time", 0)
    hub.counters.count("rejected", None)
    hub.ledger.feedback = {0: (7, 1, 0, 1), 1: (7, -1, 0, -1)}
    hub.ledger.sent.open(7)
    hub.ledger.sent.put(7, 0, [5.1, 8.9], (6, 1, 0, 1))
    hub.ledger.acked = {0: (7, [10.0, 20.0]), 1: (6, [30.0, 40.0])}
    saved = hub.snapshot()  # as the log holds it
    assert checkpoint.validate(saved, n_tasks=2, n_robots=4) is saved
    fresh = _Hub()
    tick, waiting = checkpoint.restore(saved, *fresh.parts())
    assert waiting == [0, 1]  # the members at the checkpoint, not the killed one
    assert tick == 7 and fresh.ledger.loads.tolist() == [5, 9]
    counters = fresh.counters
    assert counters.choices_in_time == 1 and counters.per_robot[0]["choices_in_time"] == 1
    assert fresh.ledger.feedback == {0: (7, 1, 0, 1), 1: (7, -1, 0, -1)}
    assert fresh.ledger.sent.get(7, 0)[0] == [5.1, 8.9]
    assert fresh.ledger.acked == {0: (7, [10.0, 20.0]), 1: (6, [30.0, 40.0])}
    assert fresh.membership.killed == {2} and fresh.membership.members == {}
    assert [e["event"] for e in fresh.membership.timeline[2]] == ["join", "leave"]
    assert fresh.ledger.restore_for(1) == {"tick": 6, "state": [30.0, 40.0]}
    assert fresh.ledger.restore_for(3) is None
    fresh.roster.resume(waiting, {r: fresh.ledger.restore_for(r) for r in fresh.ledger.acked})
    assert fresh.roster.waiting_for == [0, 1]
    assert fresh.roster.restores[1] == {"tick": 6, "state": [30.0, 40.0]}
    fresh.roster.started()  # after the first tick nobody is rolled back
    assert fresh.roster.restores is None


def test_commitments_and_lagged_observations_come_back_whole():
    timing = Timing(obs_lag=2, act_lag=1)
    hub = _Hub(timing=timing)
    hub.tick = 9
    sent, commits = hub.ledger.sent, hub.ledger.commits
    for t in (7, 8, 9):  # the rows sent at 8 and 9 still have to go out (seen at 10, 11)
        sent.open(t)
        sent.put(t, 1, [float(t), 1.0], (t - 1, 0, 1, 0))
    commits.current = {1: Commitment(0, 6, [6.0, 1.0])}
    commits.newest = {1: 7}
    commits.pending = {10: {1: Commitment(1, 7, [7.0, 1.0])}}
    hub.faults.crashed = {0: [3]}
    hub.membership.returning = {3}
    saved = hub.snapshot()
    fresh = _Hub(timing=timing)
    checkpoint.restore(saved, *fresh.parts())
    assert fresh.ledger.sent.get(8, 1) == ([8.0, 1.0], (7, 0, 1, 0))
    assert fresh.ledger.sent.get(9, 1) == ([9.0, 1.0], (8, 0, 1, 0))
    assert fresh.ledger.commits.current == commits.current
    assert fresh.ledger.commits.newest == {1: 7} and fresh.ledger.commits.pending == commits.pending
    assert fresh.faults.crashed == {0: [3]} and fresh.membership.returning == {3}


@pytest.mark.parametrize(
    "change",
    [{"tick": -1}, {"tick": "7"}, {"loads": [1]}, {"loads": [1, -2]}, {"members": [9]}],
)
def test_a_checkpoint_that_does_not_fit_the_run_is_refused(change):
    saved = {**_Hub().snapshot(), **change}
    with pytest.raises(ValueError, match="checkpoint"):
        checkpoint.validate(saved, n_tasks=2, n_robots=4)


def test_segments_are_named_in_order_without_gaps(tmp_path):
    assert segments.segment_paths(tmp_path, "lab1") == []
    (tmp_path / "lab1.mcap").write_bytes(b"")
    assert segments.next_segment(tmp_path, "lab1") == (tmp_path / "lab1.r1.mcap", 1)
    (tmp_path / "lab1.r1.mcap").write_bytes(b"")
    (tmp_path / "lab1.r3.mcap").write_bytes(b"")  # after a gap: not part of the run
    assert segments.segment_paths(tmp_path, "lab1") == [tmp_path / "lab1.mcap", tmp_path / "lab1.r1.mcap"]  # fmt: skip


@given(st.lists(st.tuples(st.booleans(), st.integers(0, 3)), max_size=60))
def test_observations_passed_over_are_counted_once_as_superseded(events):
    """A robot sent the observation of each tick answers some of them (the newest of what
    waited): every observation before an answer that it never answered is superseded."""
    ledger = _Hub().ledger
    passed, owed = 0, []
    for seen, (send, skip) in enumerate(events):
        if send:
            ledger.owe({1}, seen)
            owed.append(seen)
        if skip == 0 and owed:  # answer the newest owed
            newest = owed[-1]
            passed += ledger.answer(1, newest)
            owed = []
    sent = sum(send for send, _ in events)
    assert passed == sent - len(owed) - _answers(events)  # every one answered or passed over
    ledger.forget(1)
    assert ledger.answer(1, len(events)) == 0  # a robot that left owes nothing


def _answers(events) -> int:
    owed, n = 0, 0
    for send, skip in events:
        owed += send
        if skip == 0 and owed:
            n, owed = n + 1, 0
    return n
