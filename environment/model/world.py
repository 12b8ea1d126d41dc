"""The world of docs/model.md: loads, Poisson arrivals, noisy perception, work and feedback.

Pure numpy: no Zenoh, msgpack, clocks, logging or globals. Every function takes
arrays with optional leading batch axes, so the process emulator's environment
(``loads: (K,)``, ``stimulus: (N, K)``) and the batch simulator (``loads: (R, K)``,
``stimulus: (R, N, K)``) make the same calls and get the same bits.

Imports: numpy and :mod:`swarm.environment.model.streams` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm.environment.errors import ConfigError
from swarm.environment.model import streams

MAX_ARRIVAL_RATE = 500.0  # Poisson by inversion underflows past ~700


@dataclass(frozen=True)
class WorldParams:
    """The world's configuration. ``arrivals=None`` is static mode (no arrivals)."""

    loads: tuple[int, ...] = (100, 200, 300, 400)
    noise: float = 0.005
    arrivals: tuple[float, ...] | None = None
    arrival_decay: float = 1.0
    max_ticks: int = 10_000

    def __post_init__(self) -> None:
        object.__setattr__(self, "loads", tuple(int(x) for x in self.loads))
        if not self.loads:
            raise ConfigError("'loads' needs at least one task, e.g. 100,200,300,400")
        if min(self.loads) < 0:
            raise ConfigError(f"'loads' must all be >= 0: {list(self.loads)}")
        if not (math.isfinite(self.noise) and self.noise >= 0):
            raise ConfigError(f"'noise' must be a finite number >= 0: {self.noise}")
        if self.max_ticks < 1:
            raise ConfigError(f"'max_ticks' must be >= 1: {self.max_ticks}")
        if self.arrivals is not None:
            rates = tuple(float(x) for x in self.arrivals)
            if len(rates) == 1:
                rates = rates * self.n_tasks
            if len(rates) != self.n_tasks:
                raise ConfigError(
                    f"'arrivals' needs 1 or {self.n_tasks} rates (one per task): {list(rates)}"
                )
            if not all(0 <= r <= MAX_ARRIVAL_RATE for r in rates):
                raise ConfigError(f"'arrivals' rates must be in [0, {MAX_ARRIVAL_RATE}]: {rates}")
            object.__setattr__(self, "arrivals", rates)
            if not (math.isfinite(self.arrival_decay) and self.arrival_decay >= 0):
                raise ConfigError(f"'arrival_decay' must be >= 0: {self.arrival_decay}")

    @property
    def n_tasks(self) -> int:
        return len(self.loads)

    @property
    def dynamic(self) -> bool:
        return self.arrivals is not None

    def last_arrival_tick(self) -> int | None:
        """The last tick with a positive arrival rate; -1 if none; None if arrivals never end."""
        if not self.dynamic or max(self.arrivals) == 0:
            return -1
        if self.arrival_decay == 0:
            return None
        # lambda0 - alpha * t > 0  <=>  t < lambda0 / alpha
        return max(math.ceil(r / self.arrival_decay) - 1 for r in self.arrivals if r > 0)


def arrival_rates(params: WorldParams, tick: int) -> np.ndarray:
    """lambda_j(t) = max(0, lambda0_j - alpha * t) (eq. 13), shape (K,)."""
    return decayed_rates(np.asarray(params.arrivals, dtype=np.float64), params.arrival_decay, tick)


def decayed_rates(initial: np.ndarray, decay, tick: int) -> np.ndarray:
    """Eq. 13 for arrays: ``initial`` (..., K) rates, ``decay`` scalar or (..., 1)."""
    return np.maximum(0.0, initial - decay * tick)


def arrivals(params: WorldParams, key: np.ndarray, tick: int) -> np.ndarray:
    """Poisson arrivals per task (eq. 12); ``key`` is an ARRIVAL stream key ``(..., K)``."""
    if not params.dynamic:
        return np.zeros(np.shape(key), dtype=np.int64)
    return streams.poisson(key, tick, arrival_rates(params, tick))


def observe(loads: np.ndarray, noise, key: np.ndarray, tick: int) -> np.ndarray:
    """Each robot's noisy perception ``s = max(0, L (1 + S))``, ``S ~ N(0, noise)`` (eq. 11).

    ``loads``: (..., K); ``key``: a NOISE stream key (..., N, K); ``noise`` a float,
    or one level per leading index (shape ``loads.shape[:-1]``). Returns (..., N, K)
    in the memory layout of ``key``.

    Tasks are paired: the draw of task j (j < ceil(K/2)) gives the cosine normal to
    task j and the sine normal to task j + ceil(K/2) (independent, see
    :func:`streams.normal_pair`), so the keys of the upper half are never read.
    Computed as ``L * max(0, 1 + S)``: the same value for ``L >= 0`` and never -0.0.
    """
    true = np.asarray(loads, dtype=np.float64)
    noise = np.asarray(noise, dtype=np.float64)
    out = np.empty_like(key, dtype=np.float64)
    n_tasks = out.shape[-1]
    if not noise.any():
        out[...] = true[..., None, :]
        return out
    half = (n_tasks + 1) // 2
    radius, angle = streams.polar(key[..., :half], tick, noise[..., None, None])
    np.multiply(radius, np.cos(angle), out=out[..., :half])
    np.multiply(
        radius[..., : n_tasks - half], np.sin(angle[..., : n_tasks - half]), out=out[..., half:]
    )
    out += 1.0
    if float(noise.max()) * streams.MAX_RADIUS >= 0.999:  # else 1 + S > 0 always
        np.maximum(out, 0.0, out=out)
    out *= true[..., None, :]
    return out


def one_hot(choice: np.ndarray, n_tasks: int) -> np.ndarray:
    """(..., N) task indices (-1 idle) to a (..., N, K) boolean mask."""
    return np.asarray(choice)[..., None] == np.arange(n_tasks)


@dataclass(frozen=True)
class Work:
    """What one tick's work did. Shapes: (..., K) per task, (..., N) per robot."""

    loads: np.ndarray  # after the work
    done: np.ndarray  # load removed per task
    robots_on: np.ndarray  # choices counted per task
    performed: np.ndarray  # (..., N) the task a robot performed, -1 if none
    wasted: np.ndarray  # (...,) robots on a task with nothing left for them


def small_index(choice: np.ndarray, n_tasks: int) -> np.ndarray:
    """Task indices (-1 idle) in the narrowest signed integer type that holds them.

    Per-task masks ``choice == j`` on int8 run ~8 times faster than on int64.
    """
    dtype = np.int8 if n_tasks < 127 else np.int16 if n_tasks < 32_000 else np.int64
    return np.asarray(choice).astype(dtype, copy=False)


def apply_work(loads: np.ndarray, choice: np.ndarray, rates: np.ndarray | None) -> Work:
    """Robots work the tasks they chose: ``done = min(L, sum of w)`` (docs/model.md step 4).

    ``rates``: (N, K) integer work rates, or None for unit work. A robot performed
    task j when it chose j, ``L[j] > 0`` before the work and it can work j.
    """
    loads = np.asarray(loads, dtype=np.int64)
    choice = np.asarray(choice)
    if rates is not None:
        return _apply_rated_work(loads, choice, rates)
    n_tasks = loads.shape[-1]
    small = small_index(choice, n_tasks)
    robots_on = np.empty(np.broadcast_shapes(loads.shape, small.shape[:-1] + (1,)), np.int64)
    # task j where it has load, else -2, which no choice equals
    loaded = np.where(loads > 0, np.arange(n_tasks), -2).astype(small.dtype)
    performed_any = np.zeros(small.shape, dtype=bool)
    for j in range(n_tasks):  # per-task masks: a reduction over a size-K axis is slow
        np.add.reduce(small == j, axis=-1, dtype=np.int64, out=robots_on[..., j])
        performed_any |= small == loaded[..., j, None]
    done = np.minimum(loads, robots_on)
    performed = small + 1
    performed *= performed_any
    performed -= 1
    wasted = np.maximum(0, robots_on - loads).sum(axis=-1)
    return Work(loads - done, done, robots_on, performed.astype(np.int64), wasted)


def _apply_rated_work(loads: np.ndarray, choice: np.ndarray, rates: np.ndarray) -> Work:
    """:func:`apply_work` for heterogeneous (N, K) work rates."""
    n_tasks = loads.shape[-1]
    mask = one_hot(choice, n_tasks)
    robots_on = mask.sum(axis=-2)
    effort = (mask * rates).sum(axis=-2)
    done = np.minimum(loads, effort)
    safe = np.maximum(choice, 0)
    had_load = np.take_along_axis(loads, safe, axis=-1) > 0
    full = np.broadcast_to(rates, mask.shape)
    able = np.take_along_axis(full, safe[..., None], axis=-1)[..., 0] > 0
    performed = np.where((choice >= 0) & had_load & able, choice, -1)
    wasted = np.maximum(0, robots_on - loads).sum(axis=-1)
    return Work(loads - done, done, robots_on, performed, wasted)


def rewards(stimulus: np.ndarray, choice: np.ndarray, robots_on: np.ndarray) -> np.ndarray:
    """LA environment response (eq. 10): ``beta = 1`` iff ``s_j > 0`` and ``#R_j <= s_j``.

    ``s_j`` is the robot's own perceived count of the task it chose; an idle
    robot gets 0. Returns int8 (..., N).
    """
    n_tasks = stimulus.shape[-1]
    small = small_index(choice, n_tasks)
    crowd = np.asarray(robots_on, dtype=np.float64)  # exact for counts below 2**53
    reward = np.zeros(small.shape, dtype=bool)
    for j in range(n_tasks):
        perceived = stimulus[..., j]
        ok = perceived > 0
        ok &= crowd[..., j, None] <= perceived
        ok &= small == j
        reward |= ok
    return reward.view(np.int8)


def is_cleared(params: WorldParams, loads: np.ndarray, tick: int) -> np.ndarray:
    """True where no load is left after ``tick`` and no arrival can come later."""
    last = params.last_arrival_tick()
    if last is None or tick < last:
        return np.zeros(np.shape(loads)[:-1], dtype=bool)
    return np.asarray(loads).sum(axis=-1) == 0


def lower_bound_makespan(params: WorldParams, robots: int) -> int:
    """ceil(sum(L0) / N): the static optimum for homogeneous unit work (docs/model.md)."""
    return math.ceil(sum(params.loads) / robots)
