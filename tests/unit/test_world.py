"""The world of docs/model.md: arrivals, perception, work, rewards, clearing."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from swarm.environment.errors import ConfigError
from swarm.environment.model import oracle, streams, world
from swarm.environment.model.streams import Purpose
from swarm.environment.model.world import WorldParams

K = 4


@given(
    loads=hnp.arrays(np.int64, (3, K), elements=st.integers(0, 50)),
    choice=hnp.arrays(np.int64, (3, 12), elements=st.integers(-1, K - 1)),
)
def test_work_never_drives_a_load_negative_and_conserves(loads, choice):
    work = world.apply_work(loads, choice, None)
    assert np.all(work.loads >= 0)
    np.testing.assert_array_equal(work.loads, loads - work.done)
    np.testing.assert_array_equal(work.robots_on.sum(axis=-1), (choice >= 0).sum(axis=-1))
    np.testing.assert_array_equal(work.done, np.minimum(loads, work.robots_on))
    np.testing.assert_array_equal(work.wasted, np.maximum(0, work.robots_on - loads).sum(axis=-1))


def test_performed_needs_load_and_ability():
    rates = np.array([[1, 1, 1, 1], [0, 2, 1, 1], [1, 1, 1, 1]])
    work = world.apply_work(np.array([3, 0, 5, 1]), np.array([0, 0, 1]), rates)
    np.testing.assert_array_equal(work.performed, [0, -1, -1])  # robot 1 cannot do task 0
    np.testing.assert_array_equal(work.done, [1, 0, 0, 0])
    work = world.apply_work(np.array([3, 4, 5, 1]), np.array([1, 1, 1]), rates)
    np.testing.assert_array_equal(work.done, [0, 4, 0, 0])  # rates 1 + 2 + 1


def test_rewards_follow_eq_10_on_the_robots_own_perception():
    stimulus = np.array([[10.0, 0.0, 2.5, 1.0]] * 3)
    choice = np.array([0, 1, 2])
    assert world.rewards(stimulus, choice, np.array([3, 1, 2, 0])).tolist() == [1, 0, 1]
    # crowded: 3 robots on a task perceived as 2.5 units
    assert world.rewards(stimulus, choice, np.array([3, 1, 3, 0])).tolist() == [1, 0, 0]
    assert world.rewards(stimulus, np.array([-1, -1, -1]), np.array([0, 0, 0, 0])).tolist() == [
        0,
        0,
        0,
    ]


def test_observation_is_eq_11_and_never_negative():
    key = streams.stream_key(
        1, 0, Purpose.NOISE, robot=np.arange(20_000)[:, None], task=np.arange(K)
    )
    s = world.observe(np.array([0, 10, 100, 1000]), 0.05, key, 3)
    assert s.shape == (20_000, K) and np.all(s >= 0) and np.all(s[:, 0] == 0)
    np.testing.assert_allclose((s[:, 1:] / [10, 100, 1000]).std(axis=0), 0.05, rtol=0.03)
    np.testing.assert_array_equal(
        world.observe(np.array([1, 2, 3, 4]), 0.0, key, 3)[7], [1, 2, 3, 4]
    )
    assert world.observe(np.array([1, 1, 1, 1]), 5.0, key, 3).min() == 0.0  # max(0, .)


def test_arrival_rates_decay_to_zero_and_clearing_waits_for_them():
    params = WorldParams(loads=(0, 0, 0, 0), arrivals=(10.0,), arrival_decay=1.0)
    assert params.arrivals == (10.0,) * 4
    np.testing.assert_allclose(world.arrival_rates(params, 3), [7, 7, 7, 7])
    np.testing.assert_allclose(world.arrival_rates(params, 12), [0, 0, 0, 0])
    assert params.last_arrival_tick() == 9
    empty = np.zeros(K, dtype=np.int64)
    assert not world.is_cleared(params, empty, 8)
    assert world.is_cleared(params, empty, 9)
    assert WorldParams(arrivals=(5.0,), arrival_decay=0.0).last_arrival_tick() is None
    assert not world.is_cleared(WorldParams(arrivals=(5.0,), arrival_decay=0.0), empty, 10**6)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(loads=()),
        dict(loads=(1, -1)),
        dict(noise=-0.1),
        dict(noise=math.nan),
        dict(max_ticks=0),
        dict(arrivals=(1.0, 2.0)),
        dict(arrivals=(-1.0,)),
        dict(arrivals=(1.0,), arrival_decay=-1.0),
    ],
)
def test_bad_world_parameters_are_refused_with_the_name(kwargs):
    with pytest.raises(ConfigError) as err:
        WorldParams(**kwargs)
    assert "'" in str(err.value)


@given(loads=hnp.arrays(np.int64, (5, K), elements=st.integers(0, 40)), n=st.integers(1, 60))
def test_oracle_is_work_conserving(loads, n):
    choice = oracle.assign(loads, np.ones((n, K), dtype=np.int64))
    work = world.apply_work(loads, choice, None)
    np.testing.assert_array_equal(work.done.sum(axis=-1), np.minimum(n, loads.sum(axis=-1)))
    assert np.all(work.wasted == 0)
