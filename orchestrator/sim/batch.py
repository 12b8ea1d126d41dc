"""The batch simulator's state: per-run parameters and results, chunks of runs stepped together.

A chunk holds some runs of a batch and steps them one tick through the pure
core (``environment.world``, ``robot.policy``), arrays task-major so that the
per-task slices are contiguous. Imports numpy, the core and
``orchestrator.config``; the loop that drives chunks is :mod:`orchestrator.sim.engine`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from environment import oracle, streams, world
from environment.streams import Purpose
from orchestrator.config import RunConfig
from orchestrator.sim.workers import shared_zeros
from robot import policy as core

NEVER = np.iinfo(np.int64).max  # the last arrival tick of arrivals that never end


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


class Runs:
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
        self.zeros = shared_zeros if shared else np.zeros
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


class Chunk:
    """Some runs of a batch, stepped together; rows leave once their run is over."""

    def __init__(self, runs: Runs, rows: np.ndarray) -> None:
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
            self.record = record(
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
        """Rows whose run clears at this tick (docs/model.md, "Ending and measures"); marks them inactive."""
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


def record(tick, arrived, n_tasks, work, stimulus, choice, feedback, state) -> TickRecord:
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
