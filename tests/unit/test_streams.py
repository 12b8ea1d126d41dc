"""The counter-based streams: pure functions of their coordinates, with the right laws."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from swarm.environment.model import streams
from swarm.environment.model.streams import Purpose

seeds = st.integers(min_value=0, max_value=2**63 - 1)


@given(seed=seeds, tick=st.integers(0, 10**6), robot=st.integers(0, 10**5))
def test_a_draw_depends_only_on_its_coordinates(seed, tick, robot):
    batch = streams.stream_key(
        seed, 0, Purpose.NOISE, robot=np.arange(robot + 3)[:, None], task=np.arange(4)
    )
    single = streams.stream_key(
        seed, 0, Purpose.NOISE, robot=np.array([[robot]]), task=np.arange(4)
    )
    assert np.array_equal(streams.normal(batch, tick)[robot], streams.normal(single, tick)[0])
    assert np.array_equal(streams.uniform(batch, tick)[robot], streams.uniform(single, tick)[0])


def test_uniform_and_normal_have_their_moments():
    key = streams.stream_key(
        3, 0, Purpose.NOISE, robot=np.arange(50_000)[:, None], task=np.arange(4)
    )
    u = streams.uniform(key, 7)
    assert u.min() >= 0 and u.max() < 1
    assert abs(u.mean() - 0.5) < 0.005 and abs(u.var() - 1 / 12) < 0.002
    z = streams.normal(key, 7)
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1) < 0.01
    assert abs(np.mean(np.abs(z) > 1.96) - 0.05) < 0.003


def test_streams_differ_by_purpose_tick_and_seed():
    def draw(seed=1, purpose=Purpose.SELECT, tick=0):
        return streams.uniform(streams.stream_key(seed, 0, purpose, robot=np.arange(1000)), tick)

    base = draw()
    for other in (draw(seed=2), draw(purpose=Purpose.TIE_BREAK), draw(tick=1)):
        assert abs(np.corrcoef(base, other)[0, 1]) < 0.1
        assert not np.array_equal(base, other)


def test_poisson_matches_its_rate():
    key = streams.stream_key(5, 0, Purpose.ARRIVAL, robot=np.arange(40_000))
    for lam in (0.5, 10.0, 20.0, 150.0):
        k = streams.poisson(key, 3, np.full(key.shape, lam))
        assert k.min() >= 0
        assert abs(k.mean() - lam) < 4 * np.sqrt(lam / key.size) + 1e-9
        assert abs(k.var() / lam - 1) < 0.05
    assert streams.poisson(key, 3, np.zeros(key.shape)).sum() == 0


@given(seeds=st.lists(seeds, min_size=1, max_size=5), purpose=st.sampled_from(list(Purpose)))
def test_a_column_of_seeds_is_each_seed_alone(seeds, purpose):
    """The batch simulator folds the seeds of many configurations at once."""
    column = np.array(seeds, dtype=np.int64)[:, None]
    runs, ids = np.arange(len(seeds))[:, None], np.arange(3)
    together = streams.stream_key(
        column[..., None], runs[..., None], purpose, robot=ids[:, None], task=np.arange(2)
    )
    partial = streams.fold_robot(column, runs, purpose, robot=ids)
    for i, seed in enumerate(seeds):
        alone = streams.stream_key(seed, i, purpose, robot=ids[:, None], task=np.arange(2))
        assert np.array_equal(together[i], alone)
        assert np.array_equal(partial[i], streams.fold_robot(seed, i, purpose, robot=ids))


def test_scalar_and_broadcast_coordinates_work_as_the_emulator_uses_them():
    # the environment folds (seed, run, purpose, task) with a scalar robot, a robot folds its own id
    arrival = streams.stream_key(5, 0, Purpose.ARRIVAL, task=np.arange(4))
    assert arrival.shape == (4,)
    assert streams.poisson(arrival, 2, np.full(4, 10.0)).shape == (4,)
    one = streams.stream_key(5, 0, Purpose.SELECT, robot=np.array([3]))
    assert one.shape == (1,) and 0 <= streams.uniform(one, 9)[0] < 1
    scalar = streams.stream_key(5, 0, Purpose.CRASH)
    assert np.size(scalar) == 1 and 0 <= float(np.ravel(streams.uniform(scalar, 1))[0]) < 1
    many = streams.stream_key(5, 0, Purpose.SELECT, robot=np.arange(10))
    assert streams.uniform(many, 9)[3] == streams.uniform(one, 9)[0]


@given(
    seed=seeds,
    tick=st.one_of(st.integers(0, 10**6), st.integers(-(2**62), 2**62)),
    n=st.integers(0, streams.TINY),
    shape=st.sampled_from(["flat", "row", "column"]),
)
def test_a_few_draws_in_python_ints_equal_the_numpy_path(seed, tick, n, shape):
    """A robot's handful of draws is hashed in Python ints; a batch in numpy: the same bits."""
    key = streams.stream_key(seed, 0, Purpose.SELECT, robot=np.arange(n))
    key = {"flat": key, "row": key[None, :], "column": key[:, None]}[shape]
    batch = np.tile(key.ravel(), streams.TINY + 1)  # past TINY: the numpy path
    bits = streams.bits(key, tick)
    assert bits.shape == key.shape and bits.dtype == np.uint64
    np.testing.assert_array_equal(bits.ravel(), streams.bits(batch, tick)[:n])
    u = streams.uniform(key, tick)
    assert u.shape == key.shape and u.dtype == np.float64
    np.testing.assert_array_equal(
        u.ravel().view(np.uint64), streams.uniform(batch, tick)[:n].view(np.uint64)
    )
