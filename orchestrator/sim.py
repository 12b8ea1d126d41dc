"""The batch simulator: R independent repetitions of one configuration, vectorised.

A client of the pure core, like the process emulator: the same world and policy
calls on arrays with a leading run axis ``(R, N, K)``. Run r of a batch with
seed S is the trajectory the emulator produces in lockstep with seed S for
r = 0 (the emulator is run 0).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from environment import oracle, streams, world
from environment.streams import Purpose
from orchestrator.config import RunConfig
from robot import policy as core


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


class Keys:
    """The fixed parts of every stream a batch draws from."""

    def __init__(self, cfg: RunConfig) -> None:
        runs = np.arange(cfg.runs)
        ids = np.arange(cfg.robots)
        tasks = np.arange(cfg.world.n_tasks)
        self.robot = core.RobotKeys.make(cfg.seed, ids, cfg.world.n_tasks, run=runs)
        self.noise = streams.stream_key(
            cfg.seed, runs[:, None, None], Purpose.NOISE, robot=ids[:, None], task=tasks
        )
        self.arrival = streams.stream_key(cfg.seed, runs[:, None], Purpose.ARRIVAL, task=tasks)


def simulate(
    cfg: RunConfig,
    *,
    keep_curves: bool = False,
    on_tick: Callable[[TickRecord], None] | None = None,
) -> SimResult:
    """Run ``cfg.runs`` repetitions until each clears or hits ``max_ticks``."""
    params, pol = cfg.world, cfg.policy
    R, N, K = cfg.runs, cfg.robots, params.n_tasks
    rates = cfg.rates()
    keys = Keys(cfg)
    state = core.initial_state(pol, keys.robot)
    loads = np.tile(np.asarray(params.loads, dtype=np.int64), (R, 1))
    done_runs = np.zeros(R, dtype=bool)
    makespan = np.full(R, params.max_ticks, dtype=np.int64)
    work_ticks, wasted_ticks, idle_ticks, switches = (np.zeros(R, dtype=np.int64) for _ in range(4))
    last_task = np.full((R, N), -1, dtype=np.int64)
    curves = [] if keep_curves else None
    decisions = 0
    is_oracle = cfg.algorithm == "oracle"
    oracle_rates = rates if rates is not None else np.ones((N, K), dtype=np.int64)

    for tick in range(params.max_ticks):
        arrived = world.arrivals(params, keys.arrival, tick)
        loads = loads + arrived
        if is_oracle:
            stimulus = None
            choice = oracle.assign(loads, oracle_rates)
        else:
            stimulus = world.observe(loads, params.noise, keys.noise, tick)
            choice = core.choose_task(pol, state, stimulus, keys.robot, tick)
        work = world.apply_work(loads, choice, rates)
        feedback = None
        if cfg.algorithm == "threshold":
            feedback = work.performed
            state = core.learn(pol, state, feedback)
        elif cfg.algorithm == "automata":
            feedback = world.rewards(stimulus, choice, work.robots_on)
            state = core.learn(pol, state, choice, feedback)

        active = ~done_runs
        busy = (choice >= 0).sum(axis=-1)
        work_ticks += np.where(active, busy - work.wasted, 0)
        wasted_ticks += np.where(active, work.wasted, 0)
        idle_ticks += np.where(active, N - busy, 0)
        switched = (choice >= 0) & (last_task >= 0) & (choice != last_task)
        switches += np.where(active, switched.sum(axis=-1), 0)
        last_task = np.where(choice >= 0, choice, last_task)
        decisions += int(active.sum()) * N
        loads = work.loads
        if curves is not None:
            curves.append(loads.copy())
        if on_tick is not None:
            on_tick(_record(tick, loads, arrived, work, stimulus, choice, feedback, state))

        cleared = world.is_cleared(params, loads, tick) & active
        makespan[cleared] = tick + 1
        done_runs |= cleared
        if done_runs.all():
            break

    return SimResult(
        config=cfg,
        cleared=done_runs,
        makespan=makespan,
        work_ticks=work_ticks,
        wasted_ticks=wasted_ticks,
        idle_ticks=idle_ticks,
        switches_per_robot=switches / N,
        decisions=decisions,
        curves=None if curves is None else np.stack(curves),
        final_state=state,
    )


def _record(tick, loads, arrived, work, stimulus, choice, feedback, state) -> TickRecord:
    n = choice.shape[-1]
    return TickRecord(
        tick=tick,
        loads=loads[0],
        arrivals=arrived[0],
        done=work.done[0],
        robots_on=work.robots_on[0],
        wasted=int(work.wasted[0]),
        stimulus=None if stimulus is None else stimulus[0],
        choice=choice[0],
        feedback=np.full(n, -1) if feedback is None else feedback[0],
        state=state[0],
    )
