"""The batch simulator: conservation, determinism, the oracle's optimum, bad input."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.environment.model.world import WorldParams
from swarm.orchestrator.config import RunConfig
from swarm.orchestrator.sim import simulate


def config(algorithm="threshold", selection="max", **kw):
    world = kw.pop("world", WorldParams())
    rule = {"selection": selection} if selection else None
    return RunConfig.of(algorithm, rule, world=world, **kw)


cases = st.tuples(
    st.sampled_from(["threshold", "automata", "fixed", "oracle"]),
    st.sampled_from(["max", "random"]),
)


@settings(max_examples=25, deadline=None)
@given(
    case=cases,
    seed=st.integers(0, 2**40),
    dynamic=st.booleans(),
    noise=st.sampled_from([0, 0.005, 0.2]),
)
def test_load_conservation_at_every_tick(case, seed, dynamic, noise):
    world = WorldParams(
        loads=(20, 5, 0, 30),
        noise=noise,
        arrivals=(4.0,) if dynamic else None,
        arrival_decay=1.0,
        max_ticks=300,
    )
    ticks = []
    result = simulate(config(*case, world=world, robots=7, seed=seed), on_tick=ticks.append)
    previous = np.array(world.loads)
    for rec in ticks:
        assert np.all(rec.loads >= 0)
        np.testing.assert_array_equal(rec.loads, previous + rec.arrivals - rec.done)
        previous = rec.loads
    if result.cleared[0]:
        assert result.makespan[0] == len(ticks) and previous.sum() == 0


@settings(max_examples=10, deadline=None)
@given(case=cases, seed=st.integers(0, 2**40))
def test_the_same_seed_gives_the_same_trajectory(case, seed):
    world = WorldParams(loads=(30, 10, 20, 5), arrivals=(3.0,), max_ticks=200)
    runs = [
        simulate(config(*case, world=world, robots=9, runs=3, seed=seed), keep_curves=True)
        for _ in "ab"
    ]
    np.testing.assert_array_equal(runs[0].curves, runs[1].curves)
    np.testing.assert_array_equal(runs[0].final_state, runs[1].final_state)


def test_run_zero_of_a_batch_is_the_single_run():
    cfg = config("automata", "random", robots=12, runs=4, seed=77)
    batch = simulate(cfg, keep_curves=True)
    single = simulate(cfg.with_(runs=1), keep_curves=True)
    t = single.curves.shape[0]
    np.testing.assert_array_equal(single.curves[:, 0], batch.curves[:t, 0])
    np.testing.assert_array_equal(single.final_state[0], batch.final_state[0])


@pytest.mark.parametrize("robots", [1, 7, 30, 100])
def test_oracle_reaches_the_static_optimum(robots):
    result = simulate(config("oracle", robots=robots, runs=2))
    assert result.cleared.all()
    assert np.all(result.makespan == math.ceil(1000 / robots))


def test_default_threshold_max_is_near_the_optimum():
    result = simulate(config("threshold", "max", runs=20, seed=3))
    assert result.cleared.all() and 34 <= result.makespan.mean() <= 36
    # every robot-tick is work, waste or idle
    np.testing.assert_array_equal(
        result.work_ticks + result.wasted_ticks + result.idle_ticks, 30 * result.makespan
    )


def test_a_run_that_cannot_clear_says_so():
    result = simulate(config("threshold", world=WorldParams(max_ticks=5)))
    assert not result.cleared.any() and result.makespan[0] == 5


@pytest.mark.parametrize(
    "kwargs", [dict(robots=0), dict(runs=0), dict(seed=-1), dict(algorithm="nope")]
)
def test_bad_run_config_is_refused(kwargs):
    with pytest.raises((ValueError, LookupError)):  # config errors; an unknown policy
        config(**kwargs)
