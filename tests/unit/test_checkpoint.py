"""Checkpoints: what the environment writes is what a resumed one restores, through JSON."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from swarm.environment.hub import checkpoint
from swarm.environment.hub.counters import Counters
from swarm.environment.hub.membership import Membership
from swarm.environment.log import segments
from swarm.environment.model.commitments import Commitment, Commitments
from swarm.environment.model.faults import FaultModel
from swarm.environment.model.feedback import SentObservations
from swarm.environment.model.injection import Injection
from swarm.environment.model.timing import Timing


def _node(robots: int = 4, timing: Timing | None = None) -> SimpleNamespace:
    m = Membership(robots, "1.0")
    timing = timing or Timing()
    node = SimpleNamespace(
        membership=m, counters=Counters(), feedback={}, sent=SentObservations(), acked={},
        tick=-1, loads=np.zeros(2, dtype=np.int64), resumed=False, timing=timing,
        commits=Commitments(timing), expected=robots, crashed={},
        injection=Injection(FaultModel(), 0, robots),
    )  # fmt: skip
    return node


def test_a_checkpoint_restores_the_run_where_it_was():
    node = _node()
    for robot in (0, 1, 2):
        node.membership.token(robot, True)
        info = {"pid": 10 + robot, "host": "h", "version": "1.0", "joined_tick": 0}
        node.membership.admit(robot, 100 + robot, info)
    node.membership.kill(2, tick=3)
    node.tick, node.loads = 7, np.array([5, 9])
    node.counters.count("choices_in_time", 0)
    node.counters.count("rejected", None)
    node.feedback = {0: (7, 1, 0, 1), 1: (7, -1, 0, -1)}
    node.sent.open(7)
    node.sent.put(7, 0, [5.1, 8.9], (6, 1, 0, 1))
    node.acked = {0: (7, [10.0, 20.0]), 1: (6, [30.0, 40.0])}
    saved = json.loads(json.dumps(checkpoint.snapshot(node)))  # as the log holds it
    assert checkpoint.validate(saved, n_tasks=2, n_robots=4) is saved
    fresh = _node()
    waiting = checkpoint.restore(fresh, saved)
    assert waiting == [0, 1]  # the members at the checkpoint, not the killed one
    assert fresh.tick == 7 and fresh.loads.tolist() == [5, 9]
    assert (
        fresh.counters.choices_in_time == 1 and fresh.counters.per_robot[0]["choices_in_time"] == 1
    )
    assert fresh.feedback == {0: (7, 1, 0, 1), 1: (7, -1, 0, -1)}
    assert fresh.sent.get(7, 0)[0] == [5.1, 8.9]
    assert fresh.acked == {0: (7, [10.0, 20.0]), 1: (6, [30.0, 40.0])}
    assert fresh.membership.killed == {2} and fresh.membership.members == {}
    assert [e["event"] for e in fresh.membership.timeline[2]] == ["join", "leave"]
    fresh.resumed = True
    assert checkpoint.restore_for(fresh, 1) == {"tick": 6, "state": [30.0, 40.0]}
    assert checkpoint.restore_for(fresh, 3) is None
    fresh.resumed = False  # after the first tick nobody is rolled back
    assert checkpoint.restore_for(fresh, 1) is None


def test_commitments_and_lagged_observations_come_back_whole():
    timing = Timing(obs_lag=2, act_lag=1)
    node = _node(timing=timing)
    node.tick = 9
    for t in (7, 8, 9):  # the rows sent at 8 and 9 still have to go out (seen at 10, 11)
        node.sent.open(t)
        node.sent.put(t, 1, [float(t), 1.0], (t - 1, 0, 1, 0))
    node.commits.current = {1: Commitment(0, 6, [6.0, 1.0])}
    node.commits.newest = {1: 7}
    node.commits.pending = {10: {1: Commitment(1, 7, [7.0, 1.0])}}
    node.crashed = {0: [3]}
    node.membership.returning = {3}
    saved = json.loads(json.dumps(checkpoint.snapshot(node)))
    fresh = _node(timing=timing)
    checkpoint.restore(fresh, saved)
    assert fresh.sent.get(8, 1) == ([8.0, 1.0], (7, 0, 1, 0))
    assert fresh.sent.get(9, 1) == ([9.0, 1.0], (8, 0, 1, 0))
    assert fresh.commits.current == node.commits.current
    assert fresh.commits.newest == {1: 7} and fresh.commits.pending == node.commits.pending
    assert fresh.crashed == {0: [3]} and fresh.membership.returning == {3}


@pytest.mark.parametrize(
    "change",
    [{"tick": -1}, {"tick": "7"}, {"loads": [1]}, {"loads": [1, -2]}, {"members": [9]}],
)
def test_a_checkpoint_that_does_not_fit_the_run_is_refused(change):
    node = _node()
    saved = {**json.loads(json.dumps(checkpoint.snapshot(node))), **change}
    with pytest.raises(ValueError, match="checkpoint"):
        checkpoint.validate(saved, n_tasks=2, n_robots=4)


def test_segments_are_named_in_order_without_gaps(tmp_path):
    assert segments.segment_paths(tmp_path, "lab1") == []
    (tmp_path / "lab1.mcap").write_bytes(b"")
    assert segments.next_segment(tmp_path, "lab1") == (tmp_path / "lab1.r1.mcap", 1)
    (tmp_path / "lab1.r1.mcap").write_bytes(b"")
    (tmp_path / "lab1.r3.mcap").write_bytes(b"")  # after a gap: not part of the run
    assert segments.segment_paths(tmp_path, "lab1") == [tmp_path / "lab1.mcap", tmp_path / "lab1.r1.mcap"]  # fmt: skip
