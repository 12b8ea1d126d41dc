"""Counter-based randomness: every draw is a pure function of its coordinates.

A value is ``f(seed, run, purpose, robot, task, tick)`` through a splitmix64
hash, so one robot process and a vectorised batch of ten thousand robots draw
the same numbers without replaying each other's draw order (MODEL.md,
"Randomness"). Only numpy; no state, no globals.

Coordinates that do not change during a run (seed, run, purpose, robot, task)
are folded once into a ``key`` array; each tick then costs one hash round.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)
_S11, _S32 = np.uint64(11), np.uint64(32)
_MASK32 = np.uint64(0xFFFFFFFF)
_TWO_PI = 2.0 * np.pi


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


def _mix(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser, elementwise on uint64 (wraps modulo 2**64)."""
    x = (x ^ (x >> _S30)) * _M1
    x = (x ^ (x >> _S27)) * _M2
    return x ^ (x >> _S31)


def _u64(value) -> np.ndarray:
    return np.asarray(value, dtype=np.int64).astype(np.uint64)


def stream_key(seed: int, run, purpose: Purpose, robot=0, task=0) -> np.ndarray:
    """Fold the fixed coordinates of a stream into one uint64 per element.

    ``run``, ``robot`` and ``task`` broadcast against each other, so
    ``stream_key(s, 0, P, robot=ids[:, None], task=np.arange(K))`` is a
    ``(n_robots, K)`` key.
    """
    with np.errstate(over="ignore"):
        h = _mix(_u64(seed & 0x7FFF_FFFF_FFFF_FFFF) + _GOLDEN)
        h = _mix(h ^ (_u64(run) + _GOLDEN))
        h = _mix(h ^ (_u64(int(purpose)) * _GOLDEN))
        h = _mix(h ^ (_u64(robot) + _GOLDEN))
        h = _mix(h ^ (_u64(task) * _GOLDEN + _GOLDEN))
    return np.ascontiguousarray(h)


def bits(key: np.ndarray, tick) -> np.ndarray:
    """64 random bits per element of ``key`` at ``tick``."""
    with np.errstate(over="ignore"):
        return _mix(key + (_u64(tick) + np.uint64(1)) * _GOLDEN)


def uniform(key: np.ndarray, tick) -> np.ndarray:
    """U[0, 1) float64 per element of ``key`` at ``tick`` (53 random bits)."""
    return (bits(key, tick) >> _S11).astype(np.float64) * (1.0 / 9007199254740992.0)


def normal(key: np.ndarray, tick) -> np.ndarray:
    """N(0, 1) per element of ``key`` at ``tick`` (Box-Muller on two 32-bit halves)."""
    b = bits(key, tick)
    u1 = ((b >> _S32).astype(np.float64) + 0.5) * (1.0 / 4294967296.0)  # in (0, 1)
    u2 = (b & _MASK32).astype(np.float64) * (1.0 / 4294967296.0)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(_TWO_PI * u2)


def poisson(key: np.ndarray, tick, lam: np.ndarray) -> np.ndarray:
    """Poisson(``lam``) counts per element of ``key`` at ``tick``, by inversion (eq. 12).

    Sequential search on one uniform; exact for the moderate rates the model
    uses (``lam`` up to a few hundred). ``lam <= 0`` gives 0.
    """
    lam = np.broadcast_to(np.asarray(lam, dtype=np.float64), np.shape(key))
    u = uniform(key, tick)
    k = np.zeros(lam.shape, dtype=np.int64)
    p = np.exp(-np.maximum(lam, 0.0))
    cdf = p.copy()
    active = (lam > 0) & (u >= cdf)
    limit = int(np.ceil(np.max(lam, initial=0.0) * 4 + 50))
    for _ in range(limit):
        if not active.any():
            break
        k += active
        p = np.where(active, p * lam / np.maximum(k, 1), p)
        cdf = np.where(active, cdf + p, cdf)
        active &= u >= cdf
    return k
