"""Commitments (swarm.environment.model.commitments), as properties: what each robot works on, tick by tick.

A random stream of choices (each decided on some observation tick, arriving at
some tick) against the rules of swarm.environment.model.timing, checked with an independent
reading of them.
"""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.environment.model.commitments import Commitments
from swarm.environment.model.timing import Timing

ROBOTS = 3

timings = st.builds(
    Timing,
    obs_lag=st.integers(0, 3),
    act_lag=st.integers(0, 3),
    on_silence=st.sampled_from(["persist", "idle"]),
    max_staleness=st.none() | st.integers(0, 6),
)
# per tick: the choices that arrive, (robot, how many ticks old its observation is, task)
arrivals = st.lists(
    st.lists(st.tuples(st.integers(0, ROBOTS - 1), st.integers(0, 5), st.integers(0, 3))),
    min_size=1,
    max_size=25,
)


def _play(timing: Timing, ticks):
    """Run the stream; yields (tick, working, fresh, staleness, what arrived and how)."""
    c = Commitments(timing)
    for tick, came in enumerate(ticks):
        outcome = []
        for robot, age, task in came:
            seen = max(0, tick - age)  # a tick's observation: never before the first
            code, _ = c.check(robot, seen, tick)
            effect = None if code else c.offer(robot, seen, task, [float(seen)], tick)
            outcome.append((robot, seen, task, code, effect))
        working, fresh, stale = c.close(tick, set(range(ROBOTS)))
        yield tick, working, fresh, stale, outcome


@settings(max_examples=300, deadline=None)
@given(timings, arrivals)
def test_a_commitment_is_the_newest_counted_choice_once_it_takes_effect(timing, ticks):
    newest: dict[int, int] = {}  # robot -> newest accepted observation tick
    due: dict[int, dict[int, tuple[int, int]]] = {}  # effect tick -> robot -> (task, seen)
    current: dict[int, tuple[int, int]] = {}
    for tick, working, fresh, stale, outcome in _play(timing, ticks):
        for robot, seen, task, code, effect in outcome:
            if seen <= newest.get(robot, -1):
                assert code == "superseded" and effect is None  # never counted
                continue
            assert code == "" and effect == tick + timing.act_lag
            newest[robot] = seen
            due.setdefault(effect, {})[robot] = (task, seen)
        arrived = due.pop(tick, {})
        current.update(arrived)
        assert fresh == set(arrived)
        for robot in range(ROBOTS):
            task_seen = current.get(robot)
            idle = task_seen is None or (timing.on_silence == "idle" and robot not in arrived)
            too_old = task_seen is not None and (
                timing.max_staleness is not None and tick - task_seen[1] > timing.max_staleness
            )
            if idle or too_old:
                assert robot not in working and robot not in stale
            else:
                assert working[robot] == task_seen[0]
                assert stale[robot] == tick - task_seen[1] >= 0


@settings(max_examples=200, deadline=None)
@given(timings, arrivals)
def test_what_a_robot_works_on_was_never_decided_on_an_older_observation(timing, ticks):
    """Superseded never replaces: the observation behind each robot's work only moves on."""
    behind: dict[int, int] = {}
    for tick, working, _, stale, _ in _play(timing, ticks):
        for robot in working:
            seen = tick - stale[robot]
            assert seen >= behind.get(robot, -1)
            behind[robot] = seen


def test_a_choice_for_a_future_observation_is_refused():
    c = Commitments(Timing())
    assert c.check(0, 5, 4)[0] == "future_tick"


def test_only_the_answer_to_this_ticks_observation_ends_the_wait():
    """Lockstep waits for each robot's answer to the observation it was sent this tick
    (tick - obs_lag); a late copy of an older answer must not end that wait."""
    c = Commitments(Timing(obs_lag=1))
    c.expected = {0, 1}
    c.offer(0, 3, 2, [0.0], tick=5)  # decided on tick 3: an old one, arriving late
    assert c.expected == {0, 1} and not c.complete
    c.offer(0, 4, 2, [0.0], tick=5)  # decided on tick 4 = 5 - obs_lag: its answer
    c.offer(1, 4, 1, [0.0], tick=5)
    assert c.complete


def test_a_robot_that_left_leaves_nothing_behind():
    c = Commitments(Timing(act_lag=2))
    c.expected = {0}
    c.offer(0, 0, 1, [0.0], tick=0)
    c.forget(0)
    assert c.close(2, {0}) == ({}, set(), {}) and c.check(0, 0, 3)[0] == ""
