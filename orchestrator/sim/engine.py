"""The batch simulator: R independent repetitions of one configuration, vectorised.

A client of the pure core, like the process emulator: the same world and policy
calls on arrays with a leading run axis ``(R, N, K)``. Run r of a batch with
seed S is the trajectory the emulator produces in lockstep with seed S for
r = 0 (the emulator is run 0).

How it goes fast without changing a result: the runs are cut into chunks of a
few hundred thousand cells, so that a tick's temporaries stay in cache; arrays
are stored task-major (K, runs, N in memory) so the core's per-task slices are
contiguous; big batches are split between worker processes (forked, results in
shared memory; threads where forking is not safe, though the GIL costs them);
a run that has cleared leaves the arrays (its final state is the one it
cleared with); and :func:`simulate_many`
steps compatible configurations as one batch, whatever their fault models (each
run follows its own: swarm.orchestrator.sim.faults). Every per-run number is a
function of that run's coordinates alone, so none of this depends on the chunk
size, the workers or the batching (tests/unit/test_sim_fast.py, test_sim_faults.py).
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from swarm.orchestrator.config import RunConfig
from swarm.orchestrator.sim.batch import Chunk, Runs, SimResult, TickRecord
from swarm.orchestrator.sim.workers import Serial, can_fork, run_forked, shared_zeros

CHUNK_CELLS = 160_000  # robots x tasks per chunk: the best of cache misses vs call overhead
PARALLEL_CELLS = 1 << 18  # below this, a second worker costs more than it gains
WORKERS = min(2, os.cpu_count() or 1)
COMPACT_FRACTION = 0.25  # drop cleared runs once they are this share of a chunk


def simulate(
    cfg: RunConfig,
    *,
    keep_curves: bool = False,
    on_tick: Callable[[TickRecord], None] | None = None,
    workers: int | None = None,
    processes: bool | None = None,
    chunk_cells: int | None = None,
) -> SimResult:
    """Run ``cfg.runs`` repetitions until each clears or hits ``max_ticks``.

    ``workers`` (default: 2 for large batches, else 1), ``processes`` (default:
    forked worker processes where that is safe, else threads) and ``chunk_cells``
    (robots x tasks stepped together) change the speed only, never a result.
    """
    return _run([cfg], keep_curves, on_tick, workers, processes, chunk_cells)[0]


def simulate_many(
    cfgs: Sequence[RunConfig],
    *,
    keep_curves: bool = False,
    workers: int | None = None,
    processes: bool | None = None,
    chunk_cells: int | None = None,
) -> list[SimResult]:
    """``[simulate(c) for c in cfgs]``, the same results bit for bit, but faster.

    Configurations with the same algorithm, policy, robots, tasks, work rates and
    timing (they may differ in seed, runs, loads, noise, arrivals, max_ticks and
    fault model) are stepped as one batch, which pays the per-tick cost once for
    all of them: a sweep over fault levels is one batch, not one per level (a run
    without faults then takes the pipeline of commitments, whose tick is the plain
    one when nothing is late or lost: tests/unit/test_sim_faults.py).
    """
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(cfgs):
        key = (c.algorithm, c.policy, c.robots, c.world.n_tasks, c.work_rates, c.timing)
        groups.setdefault(key, []).append(i)
    results: list[SimResult | None] = [None] * len(cfgs)
    for members in groups.values():
        batch = [cfgs[i] for i in members]
        for i, result in zip(
            members, _run(batch, keep_curves, None, workers, processes, chunk_cells), strict=True
        ):
            results[i] = result
    return results


def _run(cfgs, keep_curves, on_tick, workers, processes, chunk_cells) -> list[SimResult]:
    total = sum(c.runs for c in cfgs)
    cells = cfgs[0].robots * cfgs[0].world.n_tasks
    per_chunk = max(1, (chunk_cells or CHUNK_CELLS) // cells)
    if workers is None:
        workers = WORKERS if total * cells >= PARALLEL_CELLS else 1
    workers = max(1, min(workers, -(-total // per_chunk)))  # at least a chunk each
    if processes is None:
        processes = on_tick is None and can_fork()
    processes = processes and workers > 1 and on_tick is None
    runs = Runs(cfgs, shared=processes)
    max_ticks = int(runs.max_ticks.max())
    curves = runs.zeros((max_ticks, total, runs.K), dtype=np.int64) if keep_curves else None
    if processes:
        blocks = np.array_split(np.arange(total), workers)
        runs.last_tick[:] = _fork(runs, blocks, per_chunk, curves)
    else:
        _work(runs, np.arange(total), per_chunk, workers, curves, on_tick, runs.last_tick)
    return [_result(runs, g, curves) for g in range(len(cfgs))]


def _work(runs: Runs, rows, per_chunk, threads, curves, on_tick, last_tick) -> None:
    """Step ``rows`` of the batch to the end, on ``threads`` threads; ``last_tick`` per group."""
    starts = range(0, len(rows), per_chunk)
    with ThreadPoolExecutor(threads) if threads > 1 else Serial() as pool:
        chunks = list(pool.map(lambda a: Chunk(runs, rows[a : a + per_chunk]), starts))
        _loop(runs, rows, chunks, pool, curves, on_tick, last_tick)


def _loop(runs: Runs, rows, chunks: list[Chunk], pool, curves, on_tick, last_tick) -> None:
    """Step every chunk tick by tick until every configuration among ``rows`` has ended."""
    remaining = np.bincount(runs.group[rows], minlength=len(runs.cfgs))  # runs not cleared
    ended = np.zeros(len(runs.cfgs), dtype=bool)
    chunks[0].logged = on_tick is not None
    for tick in range(int(runs.max_ticks.max())):
        list(pool.map(Chunk.step, chunks, itertools.repeat(tick)))
        if on_tick is not None:
            on_tick(chunks[0].record)
        for ch in chunks:
            now = ch.cleared_now(tick)
            if now.any():
                done = ch.rows[now]
                runs.cleared[done], runs.makespan[done] = True, tick + 1
                remaining -= np.bincount(runs.group[done], minlength=len(remaining))
            if curves is not None:
                curves[tick, ch.rows] = ch.loads  # dropped runs stay at 0, their load
        ending = ~ended & ((remaining == 0) | (tick + 1 >= runs.max_ticks))
        last_tick[ending] = tick
        ended |= ending
        for ch in chunks:
            leaving = ended[runs.group[ch.rows]]
            if not leaving.all():  # drop cleared runs once they are a fair share
                idle = ~ch.active
                if ch.logged:
                    idle[0] = False  # run 0 is logged until the end
                if idle.sum() >= max(1, COMPACT_FRACTION * len(ch.rows)):
                    leaving |= idle
            if leaving.any():
                ch.drop(leaving)
        chunks = [ch for ch in chunks if len(ch.rows)]
        if not chunks:
            break


def _fork(runs: Runs, blocks: list[np.ndarray], per_chunk: int, curves) -> np.ndarray:
    """Step each block of rows in its own process; results land in shared memory.

    A block whose runs have all cleared stops early. Returns the groups' last ticks.
    """
    last = shared_zeros((len(blocks), len(runs.cfgs)), dtype=np.int64)
    last[:] = -1

    def block(w: int) -> None:
        _work(runs, blocks[w], per_chunk, 1, curves, None, last[w])

    run_forked(len(blocks), block)
    return last.max(axis=0)


def _result(runs: Runs, g: int, curves: np.ndarray | None) -> SimResult:
    """Configuration ``g``'s results."""
    rows = slice(runs.offsets[g], runs.offsets[g + 1])
    makespan = runs.makespan[rows]
    return SimResult(
        config=runs.cfgs[g],
        cleared=runs.cleared[rows],
        makespan=makespan,
        work_ticks=runs.stats[0, rows],
        wasted_ticks=runs.stats[1, rows],
        idle_ticks=runs.stats[2, rows],
        switches_per_robot=runs.stats[3, rows] / runs.N,
        decisions=int(makespan.sum()) * runs.N,  # a run decides every tick until it clears
        curves=None if curves is None else curves[: runs.last_tick[g] + 1, rows],
        final_state=runs.final_state[rows],
    )
