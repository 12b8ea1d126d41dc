"""The stand-in world the conformance suite runs a policy in, and one checked run of it.

Random counts (zeros, ties, tiny and huge values) and random feedback that keeps
the contract's rules (credited is the choice or -1, performed is credited or -1,
no reward without a credited task), all from local generators seeded by the
case, never a global one. :func:`run` checks every call against the contract
and raises :class:`Broken` with what, where and with which input.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarm.robot.policy import Feedback, Policy, RobotKeys


@dataclass(frozen=True)
class Case:
    """One input of the suite: a batch (``runs`` 0: no run axis), its seed and world."""

    seed: int
    runs: int
    robots: int
    n_tasks: int
    ticks: int
    world: int

    @property
    def lead(self) -> tuple[int, ...]:
        return ((self.runs,) if self.runs else ()) + (self.robots,)

    def keys(self) -> RobotKeys:
        run = np.arange(self.runs) if self.runs else 0
        return RobotKeys.make(self.seed, np.arange(self.robots), self.n_tasks, run=run)

    def describe(self) -> str:
        axis = f"{_n(self.runs, 'run')} x " if self.runs else ""
        return (
            f"a batch of {axis}{_n(self.robots, 'robot')} x {_n(self.n_tasks, 'task')}, seed "
            f"{self.seed}, {_n(self.ticks, 'tick')} (the check's world {self.world})"
        )


def _n(count: int, noun: str) -> str:
    return f"{count} {noun}" + ("" if count == 1 else "s")


class Broken(Exception):
    """A broken rule: the message says which, where, and with what input."""


def stimulus(world: int, tick: int, shape: tuple[int, ...]) -> np.ndarray:
    """Counts with zeros, ties (small integers), ordinary values and extremes."""
    rng = np.random.default_rng([world, tick, 0])
    kind = rng.integers(0, 4, size=shape)
    values = np.select(
        [kind == 0, kind == 1, kind == 2],
        [0.0, rng.integers(1, 6, size=shape).astype(np.float64), rng.uniform(0, 500, size=shape)],
        10.0 ** rng.uniform(-3, 6, size=shape),
    )
    return values


def feedback(world: int, tick: int, choice: np.ndarray) -> Feedback:
    """Feedback that keeps the contract: credited = the choice or -1, performed = credited or -1,
    reward 0 where nothing is credited."""
    rng = np.random.default_rng([world, tick, 1])
    choice = np.asarray(choice, dtype=np.int64)
    credited = np.where(rng.random(choice.shape) < 0.9, choice, -1)
    performed = np.where(rng.random(choice.shape) < 0.7, credited, -1)
    reward = (credited >= 0) & (rng.random(choice.shape) < 0.5)
    return Feedback(performed, credited, reward.astype(np.int8))


# --- running a policy ----------------------------------------------------------------------------


@dataclass
class Step:
    before: np.ndarray
    stimulus: np.ndarray
    choice: np.ndarray
    feedback: Feedback
    after: np.ndarray


Guard = Callable[..., object]  # guard(call name, function, *arguments) -> its result


def plain(call: str, fn: Callable, *args) -> object:
    return fn(*args)


def run(policy: Policy, params, case: Case, guard: Guard = plain) -> tuple:
    """(initial state, steps) of ``case``, every call checked against the contract."""
    keys = case.keys()
    shape = case.lead + (case.n_tasks,)
    state = guard("initial_state", policy.initial_state, params, keys)
    _state_ok("initial_state", state, shape, -1)
    first, steps = state, []
    for tick in range(case.ticks):
        s = stimulus(case.world, tick, shape)
        choice = guard("choose_task", policy.choose_task, params, state, s, keys, tick)
        _choice_ok(choice, case, tick)
        fb = feedback(case.world, tick, choice)
        after = guard("learn", policy.learn, params, state, fb)
        _state_ok("learn", after, shape, tick)
        steps.append(Step(state, s, choice, fb, after))
        state = after
    return first, steps


def _choice_ok(choice, case: Case, tick: int) -> None:
    if not isinstance(choice, np.ndarray) or choice.dtype.kind not in "iu":
        raise Broken(f"choose_task returned {what(choice)} at tick {tick}: expected integers")
    if choice.shape != case.lead:
        raise Broken(
            f"choose_task returned shape {choice.shape} at tick {tick}: expected {case.lead}"
        )
    bad = np.flatnonzero((choice.ravel() < -1) | (choice.ravel() >= case.n_tasks))
    if bad.size:
        at = np.unravel_index(bad[0], choice.shape)
        raise Broken(
            f"choose_task chose {choice[at]} for robot {robot_at(at)} at tick {tick}: "
            f"outside -1..{case.n_tasks - 1}"
        )


def _state_ok(call: str, state, shape: tuple[int, ...], tick: int) -> None:
    when = "" if tick < 0 else f" at tick {tick}"
    if not isinstance(state, np.ndarray) or state.dtype != np.float64:
        raise Broken(f"{call} returned {what(state)}{when}: expected float64")
    if state.shape != shape:
        raise Broken(f"{call} returned shape {state.shape}{when}: expected {shape}")


def what(x) -> str:
    return f"{x.dtype} {x.shape}" if isinstance(x, np.ndarray) else type(x).__name__


def robot_at(at: tuple) -> str:
    return f"{at[-1]} (run {at[0]})" if len(at) > 1 else str(at[0])


def triple(fb: Feedback) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return fb.performed, fb.credited, fb.reward


def same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def row(x: np.ndarray, at: tuple) -> np.ndarray:
    """Robot ``at``'s row of a batch array, as a batch of one (a leading axis of 1)."""
    return np.asarray(x[at])[None]
