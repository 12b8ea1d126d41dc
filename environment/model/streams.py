"""Counter-based randomness: every draw is a pure function of its coordinates.

A value is ``f(seed, run, purpose, robot, task, tick)`` through a splitmix64
hash, so one robot process and a vectorised batch of ten thousand robots draw
the same numbers without replaying each other's draw order (docs/model.md,
"Randomness"). Only numpy; no state, no globals.

Coordinates that do not change during a run (seed, run, purpose, robot, task)
are folded once into a ``key`` array; each tick then costs one hash round, and
one round gives two normals (:func:`normal_pair`).
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

_GOLDEN_INT, _MASK64 = 0x9E3779B97F4A7C15, (1 << 64) - 1
_GOLDEN = np.uint64(_GOLDEN_INT)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)
_S11 = np.uint64(11)
_TWO_PI = 2.0 * np.pi
_INV_2_53 = 1.0 / 9007199254740992.0


class Purpose(IntEnum):
    """What a draw is for; each purpose is an independent stream."""

    THRESHOLD_INIT = 1
    SELECT = 2
    TIE_BREAK = 3
    NOISE = 4
    ARRIVAL = 5
    LOSS_OBS = 6
    LOSS_CHOICE = 7
    DELAY = 8
    CRASH = 9
    POLICY = 10  # a policy's own draws (swarm.robot.policy.RobotKeys.policy_uniform)
    PARTITION = 11
    DUPLICATE = 12


def _mix(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser, elementwise on uint64 (wraps modulo 2**64)."""
    x = (x ^ (x >> _S30)) * _M1
    x = (x ^ (x >> _S27)) * _M2
    return x ^ (x >> _S31)


_M1_INT, _M2_INT = 0xBF58476D1CE4E5B9, 0x94D049BB133111EB
TINY = 16  # keys of at most this many elements hash in Python ints (a robot process's draws)


def _mix_int(x: int) -> int:
    """:func:`_mix` of one Python int in [0, 2**64): the same bits (exact modulo 2**64)."""
    x = ((x ^ (x >> 30)) * _M1_INT) & _MASK64
    x = ((x ^ (x >> 27)) * _M2_INT) & _MASK64
    return x ^ (x >> 31)


def _tiny_bits(key, tick) -> list[int] | None:
    """The bits of :func:`bits`, flat, as Python ints, for a small uint64 ``key`` and an
    integer ``tick`` (else None): eight numpy calls on a handful of elements cost more than
    the integer arithmetic (about 10 us against 1 us for one robot's draw)."""
    if not (
        type(key) is np.ndarray
        and key.size <= TINY
        and key.dtype == np.uint64
        and isinstance(tick, int | np.integer)
    ):
        return None
    step = (int(tick) + 1) * _GOLDEN_INT & _MASK64
    return [_mix_int((k + step) & _MASK64) for k in key.ravel().tolist()]


def _mix_inplace(x: np.ndarray) -> np.ndarray:
    """:func:`_mix` overwriting ``x`` (a fresh uint64 array): the same bits, two buffers, not six."""
    if np.ndim(x) == 0:  # numpy scalars cannot be written in place
        with np.errstate(over="ignore"):
            return np.asarray(_mix(np.uint64(x)))
    t = np.right_shift(x, _S30)
    x ^= t
    x *= _M1
    np.right_shift(x, _S27, out=t)
    x ^= t
    x *= _M2
    np.right_shift(x, _S31, out=t)
    x ^= t
    return x


def _u64(value) -> np.ndarray:
    return np.asarray(value, dtype=np.int64).astype(np.uint64)


def stream_key(seed: int, run, purpose: Purpose, robot=0, task=0, out=None) -> np.ndarray:
    """Fold the fixed coordinates of a stream into one uint64 per element.

    ``run``, ``robot`` and ``task`` broadcast against each other, so
    ``stream_key(s, 0, P, robot=ids[:, None], task=np.arange(K))`` is a
    ``(n_robots, K)`` key; ``seed`` may be an int64 array that broadcasts too (the
    batch simulator's runs of many configurations: the same bits as one call each). ``out``: a uint64 array of the broadcast shape to fill.
    """
    return fold_task(fold_robot(seed, run, purpose, robot), task, out)


def fold_robot(seed: int, run, purpose: Purpose, robot=0) -> np.ndarray:
    """The first four folds of :func:`stream_key`: everything but the task."""
    with np.errstate(over="ignore"):
        h = _mix(_u64(seed & 0x7FFF_FFFF_FFFF_FFFF) + _GOLDEN)
        h = _mix(h ^ (_u64(run) + _GOLDEN))
        h = _mix(h ^ (_u64(int(purpose)) * _GOLDEN))
        return _mix_inplace(np.bitwise_xor(h, _u64(robot) + _GOLDEN))


def fold_task(partial: np.ndarray, task=0, out=None) -> np.ndarray:
    """The last fold of :func:`stream_key`: ``fold_task(fold_robot(s, r, p, i), j)`` is its key."""
    with np.errstate(over="ignore"):
        if out is not None:
            return _mix_inplace(np.bitwise_xor(partial, _u64(task) * _GOLDEN + _GOLDEN, out=out))
        h = np.bitwise_xor(partial, _u64(task) * _GOLDEN + _GOLDEN, dtype=np.uint64)
        return np.ascontiguousarray(_mix_inplace(np.asarray(h)))


class DeferredKey:
    """A (..., N, K) stream key held folded to (..., N); indexing finishes the fold.

    For keys read only at a few robots (the tie-break draws of the rows that
    tie): ``key[mask]`` equals ``stream_key(...)[mask]`` and costs only the rows
    it returns.
    """

    def __init__(self, partial: np.ndarray, n_tasks: int) -> None:
        self.partial, self.n_tasks = partial, n_tasks
        self.shape = partial.shape + (n_tasks,)

    def __getitem__(self, index) -> np.ndarray:
        return fold_task(self.partial[index][..., None], np.arange(self.n_tasks))

    def take(self, index) -> DeferredKey:
        """The same deferred key for some rows only: ``key.take(m)[n]`` is ``key[m][n]``."""
        return DeferredKey(self.partial[index], self.n_tasks)

    def task(self, task: int) -> np.ndarray:
        """The (..., N) key of one task (or slot) ``task``: ``np.asarray(key)[..., task]``."""
        return fold_task(self.partial, task)

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        return fold_task(self.partial[..., None], np.arange(self.n_tasks))


def bits(key: np.ndarray, tick) -> np.ndarray:
    """64 random bits per element of ``key`` at ``tick``."""
    if (tiny := _tiny_bits(key, tick)) is not None:
        return np.array(tiny, dtype=np.uint64).reshape(key.shape)
    if isinstance(tick, int | np.integer):  # the usual case: the offset in Python ints
        step = np.uint64((int(tick) + 1) * _GOLDEN_INT & _MASK64)
    else:
        with np.errstate(over="ignore"):
            step = (_u64(tick) + np.uint64(1)) * _GOLDEN
    return _mix_inplace(np.asarray(np.add(key, step, dtype=np.uint64)))  # 0-d stays an array


def uniform(key: np.ndarray, tick) -> np.ndarray:
    """U[0, 1) float64 per element of ``key`` at ``tick`` (53 random bits)."""
    if (tiny := _tiny_bits(key, tick)) is not None:
        # (bits >> 11) < 2**53 converts exactly, and the scaling is by a power of two
        return np.array([(b >> 11) * _INV_2_53 for b in tiny], dtype=np.float64).reshape(key.shape)
    b = bits(key, tick)
    np.right_shift(b, _S11, out=b)
    u = b.view(np.int64).astype(np.float64)  # < 2**53: exact, and int64 converts faster
    u *= _INV_2_53
    return u


# Box-Muller on one 64-bit draw: 40 bits for the radius, 24 for the angle. The angle's
# cosine and sine are two independent normals, so one hash serves two tasks (see
# :func:`normal_pair`). The trigonometry is float32: numpy's float64 cos/sin are scalar
# libm calls (~10-100 ns each), its float32 ones vectorised (~1 ns), and a 24-bit angle is
# exact in float32; the radius, which carries the tails, stays float64.
_RADIUS_BITS = 40
_S_ANGLE = np.uint64(_RADIUS_BITS)
_RADIUS_MASK = np.uint64((1 << _RADIUS_BITS) - 1)
_LOG_RADIUS_SPAN = _RADIUS_BITS * math.log(2.0)
_ANGLE_STEP = np.float32(_TWO_PI / 2.0 ** (64 - _RADIUS_BITS))
MAX_RADIUS = math.sqrt(2.0 * (_LOG_RADIUS_SPAN - math.log(0.5)))
"""The largest ``|z|`` :func:`normal_pair` can return, per unit of ``scale`` (about 7.54)."""


def polar(key: np.ndarray, tick, scale=1.0) -> tuple[np.ndarray, np.ndarray]:
    """Box-Muller's radius ``scale * sqrt(-2 ln u1)`` (float64) and angle ``2 pi u2`` (float32).

    ``radius * cos(angle)`` and ``radius * sin(angle)`` are two independent
    N(0, ``scale``**2) (:func:`normal_pair`); ``scale`` broadcasts against ``key``.
    """
    b = bits(key, tick)
    angle = np.right_shift(b, _S_ANGLE).view(np.int64).astype(np.float32)  # < 2**24: exact
    angle *= _ANGLE_STEP
    np.bitwise_and(b, _RADIUS_MASK, out=b)
    radius = b.view(np.int64).astype(np.float64)
    radius += 0.5  # u1 = (bits + 0.5) / 2**40 in (0, 1): the log is finite
    np.log(radius, out=radius)
    np.subtract(_LOG_RADIUS_SPAN, radius, out=radius)  # -ln u1 >= 0
    radius *= 2.0 * np.square(scale)
    np.sqrt(radius, out=radius)
    return radius, angle


def normal_pair(key: np.ndarray, tick, scale=1.0) -> tuple[np.ndarray, np.ndarray]:
    """Two independent N(0, ``scale``**2) float64 per element of ``key`` at ``tick``.

    Box-Muller's cosine and sine of one draw. ``scale`` broadcasts against ``key``
    (a per-row noise level, say); ``scale = 0`` gives zeros.
    """
    radius, angle = polar(key, tick, scale)
    return radius * np.cos(angle), radius * np.sin(angle)


def normal(key: np.ndarray, tick) -> np.ndarray:
    """N(0, 1) per element of ``key`` at ``tick`` (the cosine half of :func:`normal_pair`)."""
    radius, angle = polar(key, tick, 1.0)
    return radius * np.cos(angle)


def poisson(key: np.ndarray, tick, lam: np.ndarray) -> np.ndarray:
    """Poisson(``lam``) counts per element of ``key`` at ``tick``, by inversion (eq. 12).

    Sequential search on one uniform; exact for the moderate rates the model
    uses (``lam`` up to a few hundred). ``lam <= 0`` gives 0. Each element stops
    at its own ``4 lam + 50`` terms, so a count never depends on its neighbours' rates.
    """
    lam = np.broadcast_to(np.asarray(lam, dtype=np.float64), np.shape(key))
    u = uniform(key, tick)
    k = np.zeros(lam.shape, dtype=np.int64)
    p = np.exp(-np.maximum(lam, 0.0))
    cdf = p.copy()
    cap = np.ceil(np.maximum(lam, 0.0) * 4 + 50)
    active = (lam > 0) & (u >= cdf)
    for _ in range(int(np.max(cap, initial=0.0))):
        if not active.any():
            break
        k += active
        p = np.where(active, p * lam / np.maximum(k, 1), p)
        cdf = np.where(active, cdf + p, cdf)
        active &= (u >= cdf) & (k < cap)
    return k
