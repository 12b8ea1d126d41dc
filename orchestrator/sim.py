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
a run that has cleared leaves the arrays (what its remaining ticks would still
do to its state is replayed on the state alone); and :func:`simulate_many`
steps compatible configurations as one batch. Every per-run number is a
function of that run's coordinates alone, so none of this depends on the chunk
size, the workers or the batching (tests/unit/test_sim_fast.py).
"""

from __future__ import annotations

import itertools
import mmap
import os
import signal
import threading
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from environment import oracle, streams, world
from environment.streams import Purpose
from orchestrator.config import RunConfig
from robot import policy as core

CHUNK_CELLS = 160_000  # robots x tasks per chunk: the best of cache misses vs call overhead
PARALLEL_CELLS = 1 << 18  # below this, a second worker costs more than it gains
WORKERS = min(2, os.cpu_count() or 1)
NEVER = np.iinfo(np.int64).max  # the last arrival tick of arrivals that never end
COMPACT_FRACTION = 0.25  # drop cleared runs once they are this share of a chunk


@dataclass(frozen=True)
class TickRecord:
    """Everything run 0 did in one tick, for the log (``--out``)."""

    tick: int
    loads: np.ndarray  # (K,) after the work
    arrivals: np.ndarray  # (K,)
    done: np.ndarray  # (K,)
    robots_on: np.ndarray  # (K,)
    wasted: int
    stimulus: np.ndarray  # (N, K) what each robot perceived
    choice: np.ndarray  # (N,)
    feedback: np.ndarray  # (N,) performed task (RTM) or reward (LA) for this tick
    state: np.ndarray  # (N, K) after learning


@dataclass(frozen=True)
class SimResult:
    """Per-run measures, each an array over the R runs."""

    config: RunConfig
    cleared: np.ndarray  # bool
    makespan: np.ndarray  # ticks until cleared; max_ticks for a run that did not clear
    work_ticks: np.ndarray
    wasted_ticks: np.ndarray
    idle_ticks: np.ndarray
    switches_per_robot: np.ndarray
    decisions: int  # robot-decisions made in all
    curves: np.ndarray | None  # (T, R, K) loads after each tick, when kept
    final_state: np.ndarray  # (R, N, K)


def task_major(x: np.ndarray) -> np.ndarray:
    """The same (..., K) values, stored with the last axis outermost in memory."""
    return np.moveaxis(np.ascontiguousarray(np.moveaxis(x, -1, 0)), 0, -1)


class Keys:
    """The fixed parts of every stream some runs draw from, task-major.

    ``segments`` are (seed, run indices) pairs, one per configuration. The values
    are those of :meth:`core.RobotKeys.make` and :func:`streams.stream_key`; only
    the memory order differs, and the tie-break key is finished on demand.
    """

    def __init__(self, segments: list[tuple[int, np.ndarray]], robots: int, n_tasks: int, init):
        ids, tasks = np.arange(robots), np.arange(n_tasks)
        half = (n_tasks + 1) // 2  # observe() reads the noise keys of the lower half only
        runs = sum(len(r) for _, r in segments)
        init_key = np.empty((n_tasks, runs, robots), dtype=np.uint64) if init else None
        noise = np.zeros((n_tasks, runs, robots), dtype=np.uint64)  # the upper half untouched
        at = 0
        for seed, run in segments:
            rows = slice(at, at + len(run))
            for key, purpose, n in (
                (init_key, Purpose.THRESHOLD_INIT, n_tasks),
                (noise, Purpose.NOISE, half),
            ):
                if key is not None:
                    task = tasks[:n, None, None]
                    streams.stream_key(seed, run[:, None], purpose, ids, task, out=key[:n, rows])
            at += len(run)
        segment_keys = [
            (
                streams.stream_key(s, r[:, None], Purpose.SELECT, robot=ids),
                streams.fold_robot(s, r[:, None], Purpose.TIE_BREAK, robot=ids),
                streams.stream_key(s, r[:, None], Purpose.ARRIVAL, task=tasks),
            )
            for s, r in segments
        ]
        select, tie, arrival = (np.concatenate(part) for part in zip(*segment_keys, strict=True))
        self.robot = core.RobotKeys(
            init=None if init_key is None else np.moveaxis(init_key, 0, -1),
            select=select,
            tie_break=streams.DeferredKey(tie, n_tasks),
        )
        self.noise = np.moveaxis(noise, 0, -1)
        self.arrival = arrival

    def keep(self, rows: np.ndarray) -> None:
        """Forget every run but ``rows`` (a mask); the initialisation key is gone by then."""
        r = self.robot
        tie = streams.DeferredKey(r.tie_break.partial[rows], r.tie_break.n_tasks)
        self.robot = core.RobotKeys(None, r.select[rows], tie)
        self.noise, self.arrival = task_major(self.noise[rows]), self.arrival[rows]


class _Runs:
    """Per-run parameters and results of a batch of configurations that share N, K and policy."""

    def __init__(self, cfgs: Sequence[RunConfig], shared: bool = False) -> None:
        first = cfgs[0]
        self.cfgs, self.policy, self.algorithm = list(cfgs), first.policy, first.algorithm
        self.N, self.K = first.robots, first.world.n_tasks
        self.rates = first.rates()
        self.oracle_rates = (
            np.ones((self.N, self.K), np.int64) if self.rates is None else self.rates
        )
        sizes = [c.runs for c in cfgs]
        self.offsets = np.concatenate([[0], np.cumsum(sizes)])
        self.group = np.repeat(np.arange(len(cfgs)), sizes)
        self.run = np.concatenate([np.arange(n) for n in sizes])
        self.seed = np.repeat([c.seed for c in cfgs], sizes)

        def per_run(values, dtype):
            return np.repeat(np.asarray(values, dtype=dtype), sizes, axis=0)

        ws = [c.world for c in cfgs]
        self.noise = per_run([w.noise for w in ws], np.float64)
        self.loads0 = per_run([w.loads for w in ws], np.int64)
        self.rates0 = per_run([w.arrivals or (0.0,) * self.K for w in ws], np.float64)
        self.decay = per_run([w.arrival_decay for w in ws], np.float64)
        last = [w.last_arrival_tick() for w in ws]
        self.last_arrival = per_run([NEVER if t is None else t for t in last], np.int64)
        self.max_ticks = np.array([w.max_ticks for w in ws])
        total = int(self.offsets[-1])
        # results, written by whichever worker steps the run: in shared memory for processes
        self.zeros = _shared_zeros if shared else np.zeros
        self.cleared = self.zeros(total, dtype=bool)
        self.makespan = self.zeros(total, dtype=np.int64)
        self.makespan[:] = per_run(self.max_ticks, np.int64)
        self.stats = self.zeros((4, total), dtype=np.int64)  # work, wasted, idle, switches
        self.final_state = self.zeros((total, self.N, self.K), dtype=np.float64)
        self.saved_tick = self.zeros(total, dtype=np.int64)  # the tick final_state is as of
        self.last_tick = np.full(len(cfgs), -1)  # a group's last tick, once it has ended

    def segments(self, rows: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """(seed, run indices) for each configuration among ``rows`` (sorted)."""
        groups = self.group[rows]
        cuts = np.flatnonzero(np.diff(groups)) + 1
        return [(int(self.seed[p[0]]), self.run[p]) for p in np.split(rows, cuts)]


class _Chunk:
    """Some runs of a batch, stepped together; rows leave once their run is over."""

    def __init__(self, runs: _Runs, rows: np.ndarray) -> None:
        self.runs, self.rows = runs, rows
        self.keys = Keys(runs.segments(rows), runs.N, runs.K, init=runs.algorithm != "automata")
        self.state = task_major(core.initial_state(runs.policy, self.keys.robot))
        robot_keys = self.keys.robot  # the initialisation key is spent: let it go
        self.keys.robot = core.RobotKeys(None, robot_keys.select, robot_keys.tie_break)
        self.loads = runs.loads0[rows].copy()
        self.noise = runs.noise[rows]
        self.rates0, self.decay = runs.rates0[rows], runs.decay[rows, None]
        self.last_arrival = runs.last_arrival[rows]
        self.active = np.ones(len(rows), dtype=bool)  # not cleared yet
        self.last_task = np.full(
            (len(rows), runs.N), -1, dtype=np.int8 if runs.K < 127 else np.int64
        )
        self.stats = np.zeros((4, len(rows)), dtype=np.int64)
        self.logged, self.record = False, None  # logged: holds run 0, for on_tick

    def step(self, tick: int) -> None:
        runs, pol = self.runs, self.runs.policy
        if tick <= self.last_arrival.max(initial=-1):
            rates = world.decayed_rates(self.rates0, self.decay, tick)
            arrived = streams.poisson(self.keys.arrival, tick, rates)
            self.loads = self.loads + arrived
        else:
            arrived = None
        loads = self.loads
        if runs.algorithm == "oracle":
            stimulus = None
            choice = oracle.assign(loads, runs.oracle_rates)
        else:
            noise = self.noise[0] if (self.noise == self.noise[0]).all() else self.noise
            stimulus = world.observe(loads, noise, self.keys.noise, tick)
            choice = core.choose_task(pol, self.state, stimulus, self.keys.robot, tick)
        work = world.apply_work(loads, choice, runs.rates)
        feedback = None
        if runs.algorithm == "threshold":
            feedback = work.performed
            core.learn(pol, self.state, feedback, out=self.state)
        elif runs.algorithm == "automata":
            feedback = world.rewards(stimulus, choice, work.robots_on)
            core.learn(pol, self.state, choice, feedback, out=self.state)
        self._tally(choice, work)
        self.loads = work.loads
        if self.logged:
            self.record = _record(
                tick, arrived, runs.K, work, stimulus, choice, feedback, self.state
            )

    def _tally(self, choice: np.ndarray, work: world.Work) -> None:
        """Work, waste, idleness and switches of this tick, for the runs not cleared yet."""
        small = world.small_index(choice, self.runs.K)
        busy = work.robots_on.sum(axis=-1)
        last = self.last_task
        switched = small != last
        switched &= small >= 0
        switched &= last >= 0
        switches = np.add.reduce(switched, axis=-1, dtype=np.int64)
        for row, value in zip(
            self.stats, (busy - work.wasted, work.wasted, self.runs.N - busy, switches), strict=True
        ):
            row += value * self.active
        idle = small < 0  # keep the last task through idle ticks: last = idle ? last : choice
        last += 1
        last *= idle
        last += small

    def cleared_now(self, tick: int) -> np.ndarray:
        """Rows whose run clears at this tick (MODEL.md, Ending); marks them inactive."""
        now = self.active & (tick >= self.last_arrival) & (self.loads.sum(axis=-1) == 0)
        self.active &= ~now
        return now

    def drop(self, leaving: np.ndarray, tick: int) -> None:
        """Hand the results of ``leaving`` rows (as of ``tick``) to the batch, and forget them."""
        runs, rows = self.runs, self.rows[leaving]
        runs.final_state[rows] = self.state[leaving]
        runs.saved_tick[rows] = tick
        runs.stats[:, rows] = self.stats[:, leaving]
        keep = ~leaving
        self.rows, self.loads, self.noise = self.rows[keep], self.loads[keep], self.noise[keep]
        self.rates0, self.decay = self.rates0[keep], self.decay[keep]
        self.last_arrival, self.active = self.last_arrival[keep], self.active[keep]
        self.last_task, self.stats = self.last_task[keep], self.stats[:, keep]
        self.state = task_major(self.state[keep])
        self.keys.keep(keep)


def _record(tick, arrived, n_tasks, work, stimulus, choice, feedback, state) -> TickRecord:
    n = choice.shape[-1]
    return TickRecord(
        tick=tick,
        loads=work.loads[0],
        arrivals=np.zeros(n_tasks, dtype=np.int64) if arrived is None else arrived[0],
        done=work.done[0],
        robots_on=work.robots_on[0],
        wasted=int(work.wasted[0]),
        stimulus=None if stimulus is None else stimulus[0],
        choice=choice[0],
        feedback=np.full(n, -1) if feedback is None else feedback[0],
        state=state[0].copy(),  # the chunk's state is updated in place
    )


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

    Configurations with the same algorithm, policy, robots, tasks and work rates
    (they may differ in seed, runs, loads, noise, arrivals and max_ticks) are
    stepped as one batch, which pays the per-tick cost once for all of them.
    """
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(cfgs):
        key = (c.algorithm, c.policy, c.robots, c.world.n_tasks, c.work_rates)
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
        processes = on_tick is None and _can_fork()
    processes = processes and workers > 1 and on_tick is None
    runs = _Runs(cfgs, shared=processes)
    max_ticks = int(runs.max_ticks.max())
    curves = runs.zeros((max_ticks, total, runs.K), dtype=np.int64) if keep_curves else None
    if processes:
        blocks = np.array_split(np.arange(total), workers)
        runs.last_tick[:] = _fork(runs, blocks, per_chunk, curves)
    else:
        _work(runs, np.arange(total), per_chunk, workers, curves, on_tick, runs.last_tick)
    return [_result(runs, g, curves) for g in range(len(cfgs))]


def _work(runs: _Runs, rows, per_chunk, threads, curves, on_tick, last_tick) -> None:
    """Step ``rows`` of the batch to the end, on ``threads`` threads; ``last_tick`` per group."""
    starts = range(0, len(rows), per_chunk)
    with ThreadPoolExecutor(threads) if threads > 1 else _Serial() as pool:
        chunks = list(pool.map(lambda a: _Chunk(runs, rows[a : a + per_chunk]), starts))
        _loop(runs, rows, chunks, pool, curves, on_tick, last_tick)


def _loop(runs: _Runs, rows, chunks: list[_Chunk], pool, curves, on_tick, last_tick) -> None:
    """Step every chunk tick by tick until every configuration among ``rows`` has ended."""
    remaining = np.bincount(runs.group[rows], minlength=len(runs.cfgs))  # runs not cleared
    ended = np.zeros(len(runs.cfgs), dtype=bool)
    chunks[0].logged = on_tick is not None
    for tick in range(int(runs.max_ticks.max())):
        list(pool.map(_Chunk.step, chunks, itertools.repeat(tick)))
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
                ch.drop(leaving, tick)
        chunks = [ch for ch in chunks if len(ch.rows)]
        if not chunks:
            break


def _fork(runs: _Runs, blocks: list[np.ndarray], per_chunk: int, curves) -> np.ndarray:
    """Step each block of rows in its own process; results land in shared memory.

    Runs are independent, so a block needs nothing from another. A block whose
    runs have all cleared stops early; :func:`_result` replays what the group's
    remaining ticks would still have done to those runs. Returns the groups'
    last ticks.
    """
    last = _shared_zeros((len(blocks), len(runs.cfgs)), dtype=np.int64)
    last[:] = -1
    children, failures = [], []
    try:
        for w in range(1, len(blocks)):
            read_end, write_end = os.pipe()
            pid = os.fork()
            if pid == 0:  # the child: step its block, report, and leave without cleanup
                os.close(read_end)
                status = 0
                try:
                    _work(runs, blocks[w], per_chunk, 1, curves, None, last[w])
                except BaseException:
                    os.write(write_end, traceback.format_exc().encode())
                    status = 1
                os._exit(status)
            os.close(write_end)
            children.append((pid, read_end))
        _work(runs, blocks[0], per_chunk, 1, curves, None, last[0])
    except BaseException:
        for pid, _ in children:
            os.kill(pid, signal.SIGTERM)
        raise
    finally:
        for pid, read_end in children:
            with os.fdopen(read_end, "rb") as pipe:
                message = pipe.read().decode(errors="replace")
            _, status = os.waitpid(pid, 0)
            if status:
                failures.append(message or f"exit status {status}")
    if failures:
        raise RuntimeError(f"a simulation worker process failed:\n{failures[0]}")
    return last.max(axis=0)


def _can_fork() -> bool:
    """Forking is safe here: a POSIX fork, and no other Python thread holding locks."""
    return hasattr(os, "fork") and threading.active_count() == 1


def _shared_zeros(shape, dtype) -> np.ndarray:
    """Zeros in anonymous shared memory: what a forked child writes, the parent reads."""
    dtype = np.dtype(dtype)
    size = int(np.prod(shape)) * dtype.itemsize
    buffer = mmap.mmap(-1, max(size, 1))  # MAP_SHARED | MAP_ANONYMOUS: zero-filled, lazy
    return np.frombuffer(buffer, dtype=dtype, count=int(np.prod(shape))).reshape(shape)


def _result(runs: _Runs, g: int, curves: np.ndarray | None) -> SimResult:
    """Configuration ``g``'s results, after replaying the ticks its cleared runs skipped."""
    rows = slice(runs.offsets[g], runs.offsets[g + 1])
    behind = np.flatnonzero(runs.saved_tick[rows] < runs.last_tick[g]) + runs.offsets[g]
    _replay_idle_ticks(runs, behind, runs.last_tick[g])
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


def _replay_idle_ticks(runs: _Runs, rows: np.ndarray, last_tick: int) -> None:
    """What a cleared run's remaining ticks do to its state, without the rest of the tick.

    With no load left a robot perceives 0 everywhere, so an RTM robot idles and
    raises every threshold (eq. 3), and an LA robot is never rewarded (no change).
    The same ``learn`` call as a full tick makes, so the same bits.
    """
    if runs.algorithm != "threshold" or not len(rows):
        return
    left = last_tick - runs.saved_tick[rows]
    state = runs.final_state[rows]
    idle = np.full(state.shape[:-1], -1)
    for i in range(int(left.max())):
        more = left > i
        before = state[more]
        after = core.learn(runs.policy, before, idle[more])
        if np.array_equal(after, before):
            break  # every threshold at theta_max: nothing changes any more
        state[more] = after
    runs.final_state[rows] = state


class _Serial:
    """A stand-in for the thread pool when one thread does everything."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        return None

    @staticmethod
    def map(fn, *items):
        return map(fn, *items)
