"""The batch simulator's state: per-run parameters and results, chunks of runs stepped together.

A chunk holds some runs of a batch and steps them one tick through the pure
core (``swarm.environment.model.world``, ``swarm.robot.policy``), arrays task-major so that the
per-task slices are contiguous. Imports numpy, the core and
``swarm.orchestrator.config``; the loop that drives chunks is :mod:`swarm.orchestrator.sim.engine`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarm.environment.model import oracle, streams, world
from swarm.orchestrator.config import ORACLE_TIMING, ORACLES, RunConfig
from swarm.orchestrator.sim.faults import BatchFaults, TickFaults
from swarm.orchestrator.sim.keys import Keys, task_major
from swarm.orchestrator.sim.pipeline import Pipeline
from swarm.orchestrator.sim.workers import shared_zeros
from swarm.robot.contract import check_choice, check_state
from swarm.robot.errors import PolicyLoadError
from swarm.robot.policy import Feedback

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
    choice: np.ndarray  # (N,) the choices that counted (-1: idle, or did not arrive)
    feedback: Feedback | None  # (N,) each: what the robots learnt from this tick (None: oracle)
    state: np.ndarray  # (N, K) after learning
    made: np.ndarray | None = None  # (N,) the choices made, whether they arrived or not
    decides: np.ndarray | None = None  # (N,) bool: robots that got their observation
    counts: np.ndarray | None = None  # (N,) bool: ... and whose choice arrived
    alive: int | None = None  # robots in the run (not crashed); None: all
    staleness: np.ndarray | None = None  # (N,) ticks since the work's observation (-1 idle)
    fresh: np.ndarray | None = None  # (N,) bool: a choice renewed the robot's commitment
    faults: TickFaults | None = None  # run 0's fault masks this tick, (N,) each (the log's /fault)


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


class Runs:
    """Per-run parameters and results of a batch of configurations that share N, K and policy."""

    def __init__(self, cfgs: Sequence[RunConfig], shared: bool = False) -> None:
        first = cfgs[0]
        self.cfgs, self.spec, self.algorithm = list(cfgs), first.policy, first.algorithm
        self.policy, self.params = self.spec.policy, self.spec.params
        self.oracle = self.algorithm in ORACLES
        if self.policy is None and not self.oracle:  # a log's policy, not installed here
            raise PolicyLoadError(
                f"policy {self.spec.name!r} cannot be loaded here: install the package that "
                "provides it to simulate it"
            )
        self.N, self.K = first.robots, first.world.n_tasks
        self.faulty = any(c.faults.any for c in cfgs)  # then every run takes the pipeline
        self.timing = first.timing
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
        self.final_state = self.zeros((total, self.N, self.K), dtype=np.float64)  # at the run's end
        self.last_tick = np.full(len(cfgs), -1)  # a group's last tick, once it has ended

    def segments(self, rows: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """(seed, run indices) for each configuration among ``rows`` (sorted)."""
        groups = self.group[rows]
        cuts = np.flatnonzero(np.diff(groups)) + 1
        return [(int(self.seed[p[0]]), self.run[p]) for p in np.split(rows, cuts)]

    def fault_models(self, rows: np.ndarray) -> list:
        """The fault model of each configuration among ``rows``, in :meth:`segments` order."""
        groups = self.group[rows]
        firsts = np.flatnonzero(np.diff(groups, prepend=-1))
        return [self.cfgs[g].faults for g in groups[firsts]]


class Chunk:
    """Some runs of a batch, stepped together; rows leave once their run is over."""

    def __init__(self, runs: Runs, rows: np.ndarray) -> None:
        self.runs, self.rows = runs, rows
        self.keys = Keys(runs.segments(rows), runs.N, runs.K)
        shape = (len(rows), runs.N, runs.K)
        if runs.oracle:
            state = np.zeros(shape)
        else:
            state = runs.policy.initial_state(runs.params, self.keys.robot)
            check_state(runs.spec, "initial_state", state, shape, 0)
        self.state = task_major(state)
        self.keys.robot = self.keys.robot.without_init()  # spent: let it go
        self.faults = self.pipe = None
        if runs.faulty or not runs.timing.default:
            self.pipe = Pipeline(runs.timing, len(rows), runs.N, runs.K)
        if runs.faulty:
            models, segments = runs.fault_models(rows), runs.segments(rows)
            self.faults = BatchFaults(models, segments, runs.N, runs.timing.obs_lag)
            self.now = self.faults.advance(0)  # the faults of the tick about to be stepped
            fresh = self.faults.fresh.any()  # some restart is a new process: keep its start
            self.initial = state.copy() if fresh else None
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
        if self.pipe is not None:
            self._step_through_pipeline(tick)
            return
        runs = self.runs
        arrived = self._arrivals(tick)
        loads = self.loads
        feedback = None
        if runs.oracle:
            stimulus = None
            choice = oracle.assign(loads, runs.oracle_rates)
            work = world.apply_work(loads, choice, runs.rates)
        else:
            noise = self.noise[0] if (self.noise == self.noise[0]).all() else self.noise
            stimulus = world.observe(loads, noise, self.keys.noise, tick)
            pol, params = runs.policy, runs.params
            choice = pol.choose_task(params, self.state, stimulus, self.keys.robot, tick)
            check_choice(runs.spec, choice, self.state.shape[:-1], runs.K, tick)
            work = world.apply_work(loads, choice, runs.rates)

            def reward(stimulus=stimulus, choice=choice, on=work.robots_on):
                return world.rewards(stimulus, choice, on)  # only if the policy reads it

            feedback = Feedback(work.performed, choice, reward)
            state = pol.learn(params, self.state, feedback)
            if state is not self.state:
                check_state(runs.spec, "learn", state, self.state.shape, tick)
            self.state = state
        self._tally(choice, work)
        self.loads = work.loads
        if self.logged:
            self.record = record(
                tick, arrived, runs.K, work, stimulus, choice, feedback, self.state
            )

    def _arrivals(self, tick: int):
        if tick > self.last_arrival.max(initial=-1):
            return None
        rates = world.decayed_rates(self.rates0, self.decay, tick)
        arrived = streams.poisson(self.keys.arrival, tick, rates)
        self.loads = self.loads + arrived
        return arrived

    def _step_through_pipeline(self, tick: int) -> None:
        """A tick with faults or lags: decisions on the observation of tick - L reach the
        environment A ticks later; robots work on their commitments (swarm.orchestrator.sim.pipeline)."""
        runs, pipe = self.runs, self.pipe
        faults = self.now if self.faults is not None else None
        shape = self.pipe.task.shape
        everyone = np.ones(shape, dtype=bool)
        alive = everyone if faults is None else faults.alive
        if faults is not None and faults.crashed.any():
            pipe.forget(faults.crashed)
        if faults is not None and faults.restarted.any():
            pipe.restart(tick, faults.restarted)
            if self.initial is not None:  # a fresh process, in the runs whose model says so
                new = faults.restarted & self.faults.fresh[:, None]
                self.state[new] = self.initial[new]
        arrived = self._arrivals(tick)
        loads = self.loads
        feedback = made = stimulus = None
        fresh = None
        decides = everyone if faults is None else faults.decides
        counts = everyone if faults is None else faults.counts
        if runs.algorithm == ORACLE_TIMING:  # central, through the robots' lags
            choice, fresh = self._oracle_through_lags(tick, alive, decides & counts)
            work = world.apply_work(loads, choice, runs.rates)
        elif runs.oracle:  # central, no lag: it assigns its workforce
            # The workforce: the robots that work this tick. With ``persist`` a robot it
            # cannot reach works on, so it is every live robot reached now or holding a
            # commitment (not too stale); the oracle directs all of them, as if it could
            # reach them: a lower bound on any makespan under the same faults.
            force = counts & alive
            if runs.timing.on_silence == "persist":
                held = pipe.obs >= 0
                if runs.timing.max_staleness is not None:
                    held &= tick - pipe.obs <= runs.timing.max_staleness
                force = force | (alive & held)
            choice = oracle.assign(loads, runs.oracle_rates, force)
            pipe.task = np.where(force, choice, pipe.task)
            pipe.obs = np.where(counts, tick, pipe.obs)
            fresh = counts & alive
            work = world.apply_work(loads, choice, runs.rates)
        else:
            noise = self.noise[0] if (self.noise == self.noise[0]).all() else self.noise
            stimulus = world.observe(loads, noise, self.keys.noise, tick)
            pol, params = runs.policy, runs.params
            due = pipe.decision(tick, stimulus)
            if due is not None:
                seen, on = due
                made = pol.choose_task(params, self.state, on, self.keys.robot, seen)
                check_choice(runs.spec, made, self.state.shape[:-1], runs.K, seen)
                pipe.send(tick, made, seen, decides & counts, on)
                made = np.where(decides, made, -1)
            fresh = pipe.commit(tick)
            choice = pipe.working(tick, alive, fresh)
            work = world.apply_work(loads, choice, runs.rates)
            reward = world.rewards(pipe.seen, choice, work.robots_on)  # on what they decided
            feedback = pipe.feedback[tick] = Feedback(work.performed, choice, reward)
        if faults is not None:
            self.now = self.faults.advance(tick + 1)
        if not runs.oracle:
            learnt, may = pipe.learning(tick)  # what the next observation carries
            if learnt is not None:
                state = runs.policy.learn(runs.params, self.state, learnt)
                if state is not self.state:
                    check_state(runs.spec, "learn", state, self.state.shape, tick)
                    # robots that decide next tick, but not a process new at it: the
                    # feedback of a tick before it started is not its own (docs/model.md)
                    following = everyone
                    if faults is not None:
                        following = self.now.decides & ~self.now.restarted
                    np.copyto(state, self.state, where=~(following & may)[..., None])
                self.state = state
        self._tally(choice, work, faults)
        self.loads = work.loads
        if self.logged:
            self.record = record(
                tick, arrived, runs.K, work, stimulus, choice, feedback, self.state, made,
                faults, pipe.staleness(tick, choice), fresh,
            )  # fmt: skip

    def _oracle_through_lags(self, tick: int, alive, reach) -> tuple[np.ndarray, np.ndarray]:
        """The lag-aware optimum's tick (docs/model.md, "The lag-aware optimum"): its orders
        go the robots' way, through the same pipeline (decided on the observation of
        tick - L, in effect A ticks later, where the faults let them through), so that its
        workforce at ``tick`` is every robot a policy that never idles could have working
        then; it directs that workforce on the true loads of now, which is more than it
        could know (the last L + A ticks' arrivals), so no decentralised policy beats it."""
        pipe, runs = self.pipe, self.runs
        blank = np.zeros(pipe.seen.shape)
        due = pipe.decision(tick, blank)
        if due is not None:
            any_task = np.zeros(pipe.task.shape, dtype=np.int64)  # redirected when it works
            pipe.send(tick, any_task, due[0], reach, blank)
        fresh = pipe.commit(tick)
        force = pipe.working(tick, alive, fresh) >= 0
        return oracle.assign(self.loads, runs.oracle_rates, force), fresh

    def _tally(self, choice: np.ndarray, work: world.Work, faults=None) -> None:
        """Work, waste, idleness and switches of this tick, for the runs not cleared yet."""
        small = world.small_index(choice, self.runs.K)
        busy = work.robots_on.sum(axis=-1)
        last = self.last_task
        switched = small != last
        switched &= small >= 0
        switched &= last >= 0
        switches = np.add.reduce(switched, axis=-1, dtype=np.int64)
        members = self.runs.N if faults is None else faults.alive.sum(axis=-1)
        for row, value in zip(
            self.stats, (busy - work.wasted, work.wasted, members - busy, switches), strict=True
        ):
            row += value * self.active
        idle = small < 0  # keep the last task through idle ticks: last = idle ? last : choice
        last += 1
        last *= idle
        last += small

    def cleared_now(self, tick: int) -> np.ndarray:
        """Rows whose run clears at this tick (docs/model.md, "Ending and measures"); marks
        them inactive and keeps their state as the run's final state."""
        now = self.active & (tick >= self.last_arrival) & (self.loads.sum(axis=-1) == 0)
        if now.any():
            self.runs.final_state[self.rows[now]] = self.state[now]
        self.active &= ~now
        return now

    def drop(self, leaving: np.ndarray) -> None:
        """Hand the results of ``leaving`` rows to the batch, and forget them. A run still
        active (it ran to max_ticks) ends now; a cleared one kept its state when it cleared."""
        runs, rows = self.runs, self.rows[leaving]
        still = leaving & self.active
        runs.final_state[self.rows[still]] = self.state[still]
        runs.stats[:, rows] = self.stats[:, leaving]
        keep = ~leaving
        self.rows, self.loads, self.noise = self.rows[keep], self.loads[keep], self.noise[keep]
        self.rates0, self.decay = self.rates0[keep], self.decay[keep]
        self.last_arrival, self.active = self.last_arrival[keep], self.active[keep]
        self.last_task, self.stats = self.last_task[keep], self.stats[:, keep]
        self.state = task_major(self.state[keep])
        self.keys.keep(keep)
        if self.pipe is not None:
            self.pipe.keep(keep)
        if self.faults is not None:
            self.faults.keep(keep)
            self.now = self.now.take(keep)
            if self.initial is not None:
                self.initial = self.initial[keep]


def record(
    tick, arrived, n_tasks, work, stimulus, choice, feedback, state, made=None, faults=None,
    staleness=None, fresh=None,
) -> TickRecord:  # fmt: skip
    return TickRecord(
        tick=tick,
        loads=work.loads[0],
        arrivals=np.zeros(n_tasks, dtype=np.int64) if arrived is None else arrived[0],
        done=work.done[0],
        robots_on=work.robots_on[0],
        wasted=int(work.wasted[0]),
        stimulus=None if stimulus is None else stimulus[0],
        choice=choice[0],
        feedback=None
        if feedback is None
        else Feedback(feedback.performed[0], feedback.credited[0], feedback.reward[0]),
        state=state[0].copy(),
        made=None if made is None else made[0],
        decides=None if faults is None else faults.decides[0],
        counts=None if faults is None else faults.counts[0],
        alive=None if faults is None else int(faults.alive[0].sum()),
        staleness=None if staleness is None else staleness[0],
        fresh=None if fresh is None else fresh[0],
        faults=None if faults is None else faults.take(0),
    )
