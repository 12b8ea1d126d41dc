"""The fast simulator gives the plain tick loop's results bit for bit.

The reference below is the simulator as first written: one batch, C-order keys
from ``RobotKeys.make``, every run stepped until the last one clears. The fast
one chunks, threads, stores task-major, drops cleared runs and batches
configurations; none of that may change a bit, whatever the chunk size or the
number of threads. Also: the core does not care about memory layout, the
deferred key is the key, and the paired normals are normals.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.environment.model import oracle, streams, world
from swarm.environment.model.streams import Purpose
from swarm.environment.model.world import WorldParams
from swarm.orchestrator.config import RunConfig
from swarm.orchestrator.sim import simulate, simulate_many, task_major
from swarm.robot import automata, threshold
from swarm.robot.policy import Feedback, RobotKeys
from swarm.robot.registry import PolicySpec


def reference(cfg: RunConfig, on_tick=None):
    """The plain loop: (curves, final_state, stats, cleared, makespan, decisions, records).

    A run's final state is its state when it cleared (or at max_ticks)."""
    params, pol, pp = cfg.world, cfg.policy.policy, cfg.policy.params
    R, N, K = cfg.runs, cfg.robots, params.n_tasks
    rates = cfg.rates()
    runs, ids, tasks = np.arange(R), np.arange(N), np.arange(K)
    keys = RobotKeys.make(cfg.seed, ids, K, run=runs)
    noise_key = streams.stream_key(
        cfg.seed, runs[:, None, None], Purpose.NOISE, robot=ids[:, None], task=tasks
    )
    arrival_key = streams.stream_key(cfg.seed, runs[:, None], Purpose.ARRIVAL, task=tasks)
    state = np.zeros((R, N, K)) if cfg.oracle else pol.initial_state(pp, keys)
    final = state.copy()
    loads = np.tile(np.asarray(params.loads, dtype=np.int64), (R, 1))
    done_runs = np.zeros(R, dtype=bool)
    makespan = np.full(R, params.max_ticks)
    stats = np.zeros((4, R), dtype=np.int64)
    last_task = np.full((R, N), -1)
    curves, records, decisions = [], [], 0
    oracle_rates = rates if rates is not None else np.ones((N, K), dtype=np.int64)
    for tick in range(params.max_ticks):
        loads = loads + world.arrivals(params, arrival_key, tick)
        if cfg.oracle:
            stimulus, choice = None, oracle.assign(loads, oracle_rates)
        else:
            stimulus = world.observe(loads, params.noise, noise_key, tick)
            choice = pol.choose_task(pp, state, stimulus, keys, tick)
        work = world.apply_work(loads, choice, rates)
        if not cfg.oracle:
            reward = world.rewards(stimulus, choice, work.robots_on)
            state = pol.learn(pp, state, Feedback(work.performed, choice, reward))
        active = ~done_runs
        busy = (choice >= 0).sum(axis=-1)
        switched = (choice >= 0) & (last_task >= 0) & (choice != last_task)
        tick_stats = (busy - work.wasted, work.wasted, N - busy, switched.sum(axis=-1))
        stats += np.where(active, tick_stats, 0)
        last_task = np.where(choice >= 0, choice, last_task)
        decisions += int(active.sum()) * N
        loads = work.loads
        curves.append(loads.copy())
        records.append(
            (choice[0].copy(), state[0].copy(), None if stimulus is None else stimulus[0])
        )
        cleared = world.is_cleared(params, loads, tick) & active
        makespan[cleared] = tick + 1
        final[cleared | (~done_runs & (tick + 1 == params.max_ticks))] = state[
            cleared | (~done_runs & (tick + 1 == params.max_ticks))
        ]
        done_runs |= cleared
        if done_runs.all():
            break
    return np.stack(curves), final, stats, done_runs, makespan, decisions, records


def assert_same(result, ref):
    curves, state, stats, cleared, makespan, decisions, _ = ref
    np.testing.assert_array_equal(result.curves, curves)
    np.testing.assert_array_equal(result.final_state, state)
    for got, want in zip(
        (result.work_ticks, result.wasted_ticks, result.idle_ticks), stats, strict=False
    ):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(result.switches_per_robot, stats[3] / result.config.robots)
    np.testing.assert_array_equal(result.cleared, cleared)
    np.testing.assert_array_equal(result.makespan, makespan)
    assert result.decisions == decisions


def config(
    algorithm, selection, noise, dynamic, robots, runs, seed, max_ticks, loads=(9, 3, 0, 14)
):
    world_params = WorldParams(
        loads=loads,
        noise=noise,
        arrivals=(3.0,) if dynamic else None,
        arrival_decay=0.5,
        max_ticks=max_ticks,
    )
    rule = {"selection": selection} if algorithm in RULED else None
    return RunConfig.of(algorithm, rule, world=world_params, robots=robots, runs=runs, seed=seed)


RULED = ("threshold", "automata", "fixed", "lrp", "lrep")  # the policies with a selection rule
configs = st.builds(
    config,
    algorithm=st.sampled_from([*RULED, "ant", "proportional", "oracle"]),
    selection=st.sampled_from(["max", "random"]),
    noise=st.sampled_from([0.0, 0.005, 0.2, 2.0]),
    dynamic=st.booleans(),
    robots=st.integers(1, 6),
    runs=st.integers(1, 7),
    seed=st.integers(0, 2**40),
    max_ticks=st.sampled_from([3, 40, 400]),
)


parallel = st.sampled_from(
    [dict(workers=1), dict(workers=2, processes=False), dict(workers=2, processes=True)]
)


@settings(max_examples=40, deadline=None)
@given(cfg=configs, chunk_runs=st.integers(1, 8), workers=parallel)
def test_the_fast_simulator_is_the_plain_loop(cfg, chunk_runs, workers):
    cells = chunk_runs * cfg.robots * cfg.world.n_tasks
    result = simulate(cfg, keep_curves=True, chunk_cells=cells, **workers)
    assert_same(result, reference(cfg))


def test_threshold_random_tail_with_early_clears_and_a_cut_off():
    """Runs clear hundreds of ticks apart, and some never do: dropped runs keep their end."""
    cfg = config("threshold", "random", 0.05, False, 30, 12, 7, 900, loads=(100, 200, 300, 400))
    ref = reference(cfg)
    assert ref[3].any() and not ref[3].all()  # some clear, some hit max_ticks
    for workers, processes, runs_per_chunk in (
        (1, False, 1),
        (2, False, 3),
        (2, True, 2),
        (3, True, 1),
    ):
        cells = runs_per_chunk * cfg.robots * 4
        kw = dict(workers=workers, processes=processes, chunk_cells=cells)
        assert_same(simulate(cfg, keep_curves=True, **kw), ref)


def test_on_tick_records_run_zero_every_tick():
    cfg = config("automata", "max", 0.2, True, 6, 5, 3, 400)
    _, _, _, _, _, _, want = reference(cfg)
    got = []
    simulate(cfg, on_tick=got.append, chunk_cells=6 * 4)
    assert len(got) == len(want)
    for rec, (choice, state, stimulus) in zip(got, want, strict=True):
        np.testing.assert_array_equal(rec.choice, choice)
        np.testing.assert_array_equal(rec.state, state)
        np.testing.assert_array_equal(rec.stimulus, stimulus)


@settings(max_examples=10, deadline=None)
@given(
    cfgs=st.lists(configs, min_size=2, max_size=6),
    chunk_runs=st.integers(1, 20),
    workers=parallel,
)
def test_many_configurations_in_one_batch_are_each_alone(cfgs, chunk_runs, workers):
    cfgs = [c.with_(robots=cfgs[0].robots) for c in cfgs]  # share N, so some batch together
    cells = chunk_runs * cfgs[0].robots * 4
    together = simulate_many(cfgs, keep_curves=True, chunk_cells=cells, **workers)
    for cfg, result in zip(cfgs, together, strict=True):
        assert result.config == cfg
        assert_same(result, reference(cfg))


@pytest.mark.parametrize("algorithm", [*RULED, "ant", "proportional"])
@pytest.mark.parametrize("selection", ["max", "random"])
def test_the_core_does_not_care_about_memory_layout(algorithm, selection):
    spec = PolicySpec.make(algorithm, {"selection": selection} if algorithm in RULED else None)
    pol, params = spec.policy, spec.params
    keys = RobotKeys.make(5, np.arange(50), 4, run=np.arange(3))
    noise_key = streams.stream_key(
        5,
        np.arange(3)[:, None, None],
        Purpose.NOISE,
        robot=np.arange(50)[:, None],
        task=np.arange(4),
    )
    loads = np.array([[0, 3, 50, 7], [1, 1, 1, 1], [400, 0, 0, 2]])
    state = pol.initial_state(params, keys)
    tm = RobotKeys(keys.init, keys.select, task_major(keys.tie_break), keys.policy)
    tm_state = task_major(state)
    for tick in range(5):
        s = world.observe(loads, 0.3, noise_key, tick)
        tm_s = world.observe(loads, np.full(3, 0.3), task_major(noise_key), tick)
        np.testing.assert_array_equal(s, tm_s)
        choice = pol.choose_task(params, state, s, keys, tick)
        np.testing.assert_array_equal(choice, pol.choose_task(params, tm_state, tm_s, tm, tick))
        work = world.apply_work(loads, choice, None)
        reward = world.rewards(s, choice, work.robots_on)
        np.testing.assert_array_equal(reward, world.rewards(tm_s, choice, work.robots_on))
        fb = Feedback(work.performed, choice, reward)
        state = pol.learn(params, state, fb)
        tm_state = pol.learn(params, tm_state, fb)
        np.testing.assert_array_equal(state, tm_state)


def test_a_deferred_key_is_the_key():
    full = streams.stream_key(
        11,
        np.arange(4)[:, None, None],
        Purpose.TIE_BREAK,
        robot=np.arange(9)[:, None],
        task=np.arange(5),
    )
    partial = streams.fold_robot(11, np.arange(4)[:, None], Purpose.TIE_BREAK, robot=np.arange(9))
    deferred = streams.DeferredKey(partial, 5)
    assert deferred.shape == full.shape
    mask = np.random.default_rng(0).uniform(size=(4, 9)) > 0.6
    np.testing.assert_array_equal(deferred[mask], full[mask])
    np.testing.assert_array_equal(np.asarray(deferred), full)


def test_paired_normals_are_independent_normals():
    key = streams.stream_key(8, 0, Purpose.NOISE, robot=np.arange(200_000))
    z1, z2 = streams.normal_pair(key, 4)
    for z in (z1, z2):
        assert abs(z.mean()) < 0.01 and abs(z.std() - 1) < 0.01
        # the normal CDF at a few points, to about 3 standard errors
        for x in (-2.5, -1.0, 0.0, 0.5, 1.96):
            want = 0.5 * (1 + math.erf(x / math.sqrt(2)))
            assert abs(np.mean(z <= x) - want) < 3 * math.sqrt(want * (1 - want) / z.size) + 1e-4
    assert abs(np.corrcoef(z1, z2)[0, 1]) < 0.01
    assert abs(np.corrcoef(z1**2, z2**2)[0, 1]) < 0.01  # not just uncorrelated
    assert max(np.abs(z1).max(), np.abs(z2).max()) <= streams.MAX_RADIUS
    a, b = streams.normal_pair(key, 4, scale=np.full(key.shape, 0.5))
    np.testing.assert_array_equal(a, z1 * 0.5)
    np.testing.assert_array_equal(b, z2 * 0.5)


def test_float32_trigonometry_is_the_same_at_any_position_or_stride():
    """The angle's cos/sin must not depend on where it sits in an array (one robot vs a batch)."""
    angle = np.arange(1 << 24, dtype=np.int64).astype(np.float32) * streams._ANGLE_STEP
    for trig in (np.cos, np.sin):
        whole = trig(angle)
        np.testing.assert_array_equal(trig(angle[1::3]), whole[1::3])
        np.testing.assert_array_equal(trig(angle[::-1])[::-1], whole)
        for start in (0, 5, 77777):
            for length in (1, 3, 17):
                part = angle[start : start + length]
                np.testing.assert_array_equal(trig(part), whole[start : start + length])


def test_poisson_counts_do_not_depend_on_the_neighbours_rates():
    key = streams.stream_key(2, 0, Purpose.ARRIVAL, robot=np.arange(30_000))
    lam = np.where(np.arange(30_000) % 2, 400.0, 0.7)
    together = streams.poisson(key, 9, lam)
    alone = streams.poisson(key[::2], 9, lam[::2])
    np.testing.assert_array_equal(together[::2], alone)


@settings(deadline=None)
@given(
    sigma=st.sampled_from([1.0, 0.0, 0.37, 2.5, 1e-9]),
    seed=st.integers(0, 2**32 - 1),
)
def test_the_policy_updates_are_the_textbook_formulas_bit_for_bit(sigma, seed):
    rng = np.random.default_rng(seed)
    theta = rng.uniform(1, 100, size=(3, 40, 4))
    performed = rng.integers(-1, 4, size=(3, 40))
    mask = performed[..., None] == np.arange(4)
    want = np.clip(theta + np.where(mask, -sigma, sigma), 1.0, 100.0)
    np.testing.assert_array_equal(
        threshold.update_thresholds(theta, performed, sigma, 1.0, 100.0), want
    )
    p = rng.dirichlet(np.ones(4), size=(3, 40))
    reward = rng.integers(0, 2, size=(3, 40)).astype(np.int8)
    rate = (0.2 * (reward * (performed >= 0)))[..., None]
    want = p * (1.0 - rate) + np.where(mask, rate, 0.0)
    np.testing.assert_array_equal(automata.update_probabilities(p, performed, reward, 0.2), want)


def test_a_failing_worker_process_is_reported(monkeypatch):
    from swarm.orchestrator.sim import batch

    step = batch.Chunk.step

    def broken(chunk, tick):
        if chunk.rows[0] >= 2 and tick == 3:  # only the second worker's block
            raise ValueError("boom in the child")
        step(chunk, tick)

    monkeypatch.setattr(batch.Chunk, "step", broken)
    cfg = config("threshold", "max", 0.0, False, 3, 4, 1, 50)
    with pytest.raises(RuntimeError, match="boom in the child"):
        simulate(cfg, workers=2, processes=True, chunk_cells=12)
