"""The simulator under faults: the same bits whatever the chunking, threads or processes, the
schedule's own invariants, and a fault-aware optimum that is never beaten."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.environment.model.faults import Crash, FaultModel, Partition
from swarm.environment.model.timing import Timing
from swarm.orchestrator.config import RunConfig
from swarm.orchestrator.sim import simulate, simulate_many
from swarm.orchestrator.sim.faults import BatchFaults
from tests.unit.test_sim_fast import RULED, config, parallel

faults = st.builds(
    FaultModel,
    loss=st.sampled_from([0.0, 0.1, 0.3]),
    burst=st.sampled_from([None, 1.0, 4.0]),
    partitions=st.sampled_from([(), (Partition.parse("0-1@2-6"),), (Partition.parse("50%@1-9"),)]),
    crashes=st.sampled_from([(), (Crash.parse("1@3"),), (Crash.parse("2@2+3"),)]),
    restart=st.sampled_from(["fresh", "keep"]),
)


@settings(max_examples=40, deadline=None)
@given(
    algorithm=st.sampled_from([*RULED, "ant", "proportional", "oracle"]),
    model=faults,
    runs=st.integers(1, 6),
    robots=st.integers(1, 6),
    seed=st.integers(0, 2**40),
    chunk_runs=st.integers(1, 4),
    workers=parallel,
)
def test_faults_do_not_care_how_the_batch_is_cut(
    algorithm, model, runs, robots, seed, chunk_runs, workers
):
    cfg = config(algorithm, "max", 0.05, True, robots, runs, seed, 60).with_(faults=model)
    whole = simulate(cfg, keep_curves=True, workers=1, chunk_cells=10**9)
    cells = chunk_runs * robots * cfg.world.n_tasks
    cut = simulate(cfg, keep_curves=True, chunk_cells=cells, **workers)
    for name in ("curves", "final_state", "makespan", "work_ticks", "idle_ticks", "cleared"):
        np.testing.assert_array_equal(getattr(cut, name), getattr(whole, name))
    alone = simulate(cfg.with_(runs=1), keep_curves=True)  # run 0 is run 0, in any batch
    np.testing.assert_array_equal(alone.curves[:, 0], whole.curves[: len(alone.curves), 0])


def test_the_schedule_crashes_among_the_living_and_brings_them_back():
    model = FaultModel(crashes=(Crash.parse("3@2+4"), Crash.parse("2@4")))
    batch = BatchFaults(model, [(11, np.arange(5))], robots=8)
    alive = [batch.advance(t).alive for t in range(8)]
    assert all(a.all() for a in alive[:2]) and (alive[2].sum(axis=1) == 5).all()
    assert (alive[4].sum(axis=1) == 3).all() and (alive[4] <= alive[3]).all()  # among the living
    assert (alive[6].sum(axis=1) == 6).all()  # the first three are back
    assert not np.array_equal(alive[2][0], alive[2][1])  # each run its own victims


@settings(max_examples=25, deadline=None)
@given(
    model=faults,
    seed=st.integers(0, 2**40),
    algorithm=st.sampled_from(RULED),
    on_silence=st.sampled_from(["persist", "idle"]),
    staleness=st.sampled_from([None, 1, 3]),
)
def test_no_decentralised_policy_beats_the_fault_aware_optimum(
    model, seed, algorithm, on_silence, staleness
):
    """The oracle with the same workforce each tick is never beaten: with ``idle`` the
    robots the faults silence; with ``persist`` every live robot that works (reached, or
    holding a commitment not too stale), all of which the oracle may direct."""
    timing = Timing(on_silence=on_silence, max_staleness=staleness)
    cfg = RunConfig.of(algorithm, robots=8, runs=5, seed=seed, faults=model, timing=timing)
    cfg = cfg.with_(world=cfg.world.__class__(loads=(20, 10, 5, 30), max_ticks=400))
    best = simulate(cfg.with_(algorithm="oracle"))
    ours = simulate(cfg)
    assert (best.makespan[ours.cleared] <= ours.makespan[ours.cleared]).all()


@settings(max_examples=25, deadline=None)
@given(
    algorithm=st.sampled_from([*RULED, "ant", "proportional"]),
    runs=st.integers(1, 4),
    seed=st.integers(0, 2**40),
)
def test_the_pipeline_is_the_plain_tick_when_nothing_is_late(algorithm, runs, seed):
    """Without faults or lags every robot commits afresh every tick: the commitments' path
    (forced here by on_silence idle) steps the very run of the plain one."""
    cfg = config(algorithm, "random", 0.05, True, 5, runs, seed, 200)
    plain = simulate(cfg, keep_curves=True)
    piped = simulate(cfg.with_(timing=Timing(on_silence="idle")), keep_curves=True)
    for name in ("curves", "final_state", "makespan", "work_ticks", "idle_ticks", "cleared"):
        np.testing.assert_array_equal(getattr(piped, name), getattr(plain, name))


@settings(max_examples=12, deadline=None)
@given(
    lag=st.integers(0, 4),
    act=st.integers(0, 4),
    on_silence=st.sampled_from(["persist", "idle"]),
    staleness=st.sampled_from([None, 2, 6]),
    seed=st.integers(0, 2**40),
    model=faults,
)
def test_lags_do_not_care_how_the_batch_is_cut(lag, act, on_silence, staleness, seed, model):
    timing = Timing(obs_lag=lag, act_lag=act, on_silence=on_silence, max_staleness=staleness)
    cfg = config("threshold", "max", 0.05, False, 5, 4, seed, 300).with_(
        timing=timing, faults=model
    )
    whole = simulate(cfg, keep_curves=True, workers=1, chunk_cells=10**9)
    cut = simulate(cfg, keep_curves=True, chunk_cells=5 * 4, workers=2, processes=False)
    np.testing.assert_array_equal(cut.curves, whole.curves)
    np.testing.assert_array_equal(cut.final_state, whole.final_state)
    records = []
    simulate(cfg.with_(runs=1), on_tick=records.append)
    floor = lag + act  # a commitment is at least this stale
    for r in records:
        if r.staleness is None:  # the plain path: every robot decided this very tick
            continue
        stale = r.staleness[r.staleness >= 0]
        assert (stale >= floor).all()
        if staleness is not None:
            assert (stale <= staleness).all()


SAME = ("curves", "final_state", "makespan", "work_ticks", "wasted_ticks", "idle_ticks",
        "switches_per_robot", "cleared", "decisions")  # fmt: skip


def assert_each_alone(cfgs, together):
    for cfg, got in zip(cfgs, together, strict=True):
        want = simulate(cfg, keep_curves=True)
        assert got.config == cfg
        for name in SAME:
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)


@settings(max_examples=15, deadline=None)
@given(
    algorithm=st.sampled_from([*RULED, "ant", "proportional", "oracle"]),
    cells=st.lists(
        st.tuples(
            st.just(FaultModel()) | faults, st.integers(1, 4), st.integers(0, 2**40), st.booleans()
        ),
        min_size=2,
        max_size=6,
    ),  # fmt: skip
    lag=st.sampled_from([0, 2]),
    robots=st.integers(1, 6),
    chunk_runs=st.integers(1, 8),
    workers=parallel,
)
def test_fault_levels_in_one_batch_are_each_alone(algorithm, cells, lag, robots, chunk_runs,
                                                  workers):  # fmt: skip
    """Configurations that differ in their fault model (and seed, runs, loads) step as one
    batch: each run's schedule is its own model's, so each result is its simulate() alone."""
    timing = Timing(obs_lag=lag)
    cfgs = [
        config(algorithm, "random", 0.05, dynamic, robots, runs, seed, 80).with_(
            faults=model, timing=timing
        )
        for model, runs, seed, dynamic in cells
    ]
    cells = chunk_runs * robots * cfgs[0].world.n_tasks
    together = simulate_many(cfgs, keep_curves=True, chunk_cells=cells, **workers)
    assert_each_alone(cfgs, together)


def test_the_faults_sweep_is_one_batch_of_its_levels():
    """The sweep of `swarm experiment faults`, every level of every kind and both oracles:
    one batch per algorithm, each run what it is alone."""
    from swarm.orchestrator.experiments import faults as fx

    plan = fx.FaultPlan(algorithms=("threshold",), selections=("random",), lambdas=(3.0,),
                        robots=8, runs=2, max_ticks=150, loads=(20, 10, 5, 30))  # fmt: skip
    cfgs = [plan.config(c, r) for c in plan.cells() for r in range(plan.runs)]
    cfgs += [c.with_(algorithm="oracle") for c in cfgs]
    assert len({c.faults for c in cfgs}) > 20
    assert_each_alone(cfgs, simulate_many(cfgs, keep_curves=True))
