"""The two selection rules of the paper, for any policy's scores: the maximum and the random rule.

``max`` (the maximum principle) takes the highest score, ties broken uniformly
at random; ``random`` (the strictly random method) samples by inversion of the
cumulative scores (docs/model.md step 3, "Selection, bit for bit"). Both take
(..., N, K) scores and return (..., N) int64 choices, -1 idle. Pure numpy.

Imports: numpy, :mod:`swarm.environment.model.streams`, the contract's keys.
"""

from __future__ import annotations

import numpy as np

from swarm.environment.model import streams
from swarm.robot.policy import RobotKeys


def select(rule: str, scores: np.ndarray, keys: RobotKeys, tick: int, may_idle: bool):
    """``max`` or ``random`` on ``scores`` with the robots' own keys (for policies to call)."""
    if rule == "max":
        return select_max(scores, keys.tie_break, tick, may_idle)
    return select_random(scores, keys.select, tick, may_idle)


def select_max(scores: np.ndarray, tie_key: np.ndarray, tick: int, may_idle: bool) -> np.ndarray:
    """The maximum principle: the highest score, ties broken uniformly at random.

    With ``may_idle``, a robot whose scores are all 0 idles (-1). The tie-break
    draws are made only for the rows that tie; being a pure function of the
    coordinates, they are the same draws a full computation would make.
    """
    if scores.size <= SMALL_CELLS:
        return _select_max_compact(scores, tie_key, tick, may_idle)
    n_tasks = scores.shape[-1]
    columns = [scores[..., j] for j in range(n_tasks)]  # K is small: slices beat axis=-1
    best = columns[0].copy()
    for column in columns[1:]:
        np.maximum(best, column, out=best)
    small = np.int8 if n_tasks < 127 else np.int64
    count = np.zeros(best.shape, dtype=small)
    choice = np.zeros(best.shape, dtype=small)  # the best task, where it is unique
    hit = np.empty(best.shape, dtype=bool)
    for j, column in enumerate(columns):
        np.equal(column, best, out=hit)
        count += hit
        if j:
            choice += np.multiply(hit, j, dtype=small)
    tied = count > 1
    positive = best > 0
    if may_idle:
        tied &= positive
    if tied.any():
        draw = streams.uniform(tie_key[tied], tick)
        at_best = np.stack([column[tied] == best[tied] for column in columns], axis=-1)
        choice[tied] = np.where(at_best, draw, -1.0).argmax(axis=-1)
    if may_idle:
        choice += 1
        choice *= positive
        choice -= 1
    return choice.astype(np.int64)


def select_random(scores: np.ndarray, key: np.ndarray, tick: int, may_idle: bool) -> np.ndarray:
    """The strictly random method: one U(0,1) draw, inversion of the cumulative scores.

    For RTM the scores are normalised by ``max(1, sum T)`` and the leftover mass
    is "do nothing" (-1); LA scores are a distribution and never idle. The
    normalisation scales the draw (``u * max(1, sum T)``) rather than dividing the
    K partial sums; the sums run over tasks in index order.
    """
    if scores.size <= SMALL_CELLS:
        return _select_random_compact(scores, key, tick, may_idle)
    n_tasks = scores.shape[-1]
    cumulative = [scores[..., 0]]
    for j in range(1, n_tasks):
        cumulative.append(cumulative[-1] + scores[..., j])
    u = streams.uniform(key, tick)
    if may_idle:
        u *= np.maximum(1.0, cumulative[-1])
    small = np.int8 if n_tasks < 127 else np.int64
    choice = np.zeros(u.shape, dtype=small)
    for partial in cumulative:
        choice += partial <= u
    if may_idle:  # past the last task: idle
        choice -= np.multiply(choice >= n_tasks, n_tasks + 1, dtype=small)
    else:
        np.minimum(choice, n_tasks - 1, out=choice)
    return choice.astype(np.int64)


# --- a few robots (one robot process: (1, K)) --------------------------------------------------
# The batch paths above loop over tasks with per-task slices, which pays off on large
# arrays; for a handful of cells the call count dominates, so these take fewer calls. The
# operations are exact (max, comparisons) or the same float operations in the same order,
# so both paths give the same bits (tests/unit/test_policy.py checks it).

SMALL_CELLS = 64


def _select_max_compact(scores, tie_key, tick, may_idle):
    return _tiny_or_small(_select_max_tiny, _select_max_small, scores, tie_key, tick, may_idle)


def _select_max_small(scores, tie_key, tick, may_idle):
    best = scores.max(axis=-1)
    is_best = scores == best[..., None]
    choice = is_best.argmax(axis=-1)
    tied = is_best.sum(axis=-1) > 1
    positive = best > 0
    if may_idle:
        tied &= positive
    if tied.any():
        draw = streams.uniform(tie_key[tied], tick)
        choice[tied] = np.where(is_best[tied], draw, -1.0).argmax(axis=-1)
    if may_idle:
        choice = np.where(positive, choice, -1)
    return choice.astype(np.int64)


def _select_random_compact(scores, key, tick, may_idle):
    return _tiny_or_small(_select_random_tiny, _select_random_small, scores, key, tick, may_idle)


def _select_random_small(scores, key, tick, may_idle):
    n_tasks = scores.shape[-1]
    cumulative = np.cumsum(scores, axis=-1)  # in task order, as the batch path adds them
    u = streams.uniform(key, tick)
    if may_idle:
        u *= np.maximum(1.0, cumulative[..., -1])
    choice = (cumulative <= u[..., None]).sum(axis=-1)
    if may_idle:
        return np.where(choice >= n_tasks, -1, choice).astype(np.int64)
    return np.minimum(choice, n_tasks - 1).astype(np.int64)


# --- one robot, in Python floats ---------------------------------------------------------------
# A robot process's (1, K) scores: each numpy call costs about a microsecond whatever its size,
# so for a few cells the same comparisons and the same additions, in the same order, are done
# on Python floats (IEEE doubles, as numpy's): the same choices. A NaN score (whose order
# Python's max() and numpy's maximum treat differently) goes to the numpy path above.

TINY_CELLS = (
    16  # at most this many cells: Python floats (swarm.robot.threshold, swarm.robot.automata too)
)


def _tiny_or_small(tiny, small, scores, key, tick, may_idle):
    """The Python-float path for a few cells, unless it hands the case (a NaN) to numpy's."""
    if scores.size <= TINY_CELLS and scores.ndim:
        choice = tiny(scores, key, tick, may_idle)
        if choice is not None:
            return choice
    return small(scores, key, tick, may_idle)


def _select_max_tiny(scores, tie_key, tick, may_idle):
    n_tasks = scores.shape[-1]
    rows = scores.reshape(-1, n_tasks).tolist()
    choice, tied = [], []
    for row in rows:
        total = sum(row)
        if total != total:  # a NaN (or inf - inf): the numpy path decides
            return None
        best = max(row)
        positive = best > 0
        tie = row.count(best) > 1 and (positive or not may_idle)
        tied.append(tie)
        choice.append(row.index(best) if positive or not may_idle else -1)
    if any(tied):  # the draws of the rows that tie, as the numpy path makes them
        whole = all(tied) and type(tie_key) is np.ndarray and tie_key.shape == scores.shape
        keys = tie_key if whole else tie_key[np.array(tied).reshape(scores.shape[:-1])]
        draws = iter(streams.uniform(keys, tick).reshape(-1, n_tasks).tolist())
        for i, tie in enumerate(tied):
            if tie:
                draw, row = next(draws), rows[i]
                best = max(row)
                at_best = [d if v == best else -1.0 for v, d in zip(row, draw, strict=True)]
                choice[i] = at_best.index(max(at_best))
    return np.array(choice, dtype=np.int64).reshape(scores.shape[:-1])


def _select_random_tiny(scores, key, tick, may_idle):
    n_tasks = scores.shape[-1]
    rows = scores.reshape(-1, n_tasks).tolist()
    draws = streams.uniform(key, tick).reshape(-1).tolist()
    if len(draws) != len(rows):
        return None  # a key that broadcasts: the numpy path
    choice = []
    for row, u in zip(rows, draws, strict=True):
        cumulative, partial = [], 0.0
        for j, v in enumerate(row):
            partial = v if j == 0 else partial + v  # in task order, as np.cumsum adds them
            cumulative.append(partial)
        if partial != partial:  # a NaN (or inf - inf): the numpy path decides
            return None
        if may_idle:
            u *= max(1.0, partial)
        picked = sum(1 for c in cumulative if c <= u)
        if may_idle:
            choice.append(-1 if picked >= n_tasks else picked)
        else:
            choice.append(min(picked, n_tasks - 1))
    return np.array(choice, dtype=np.int64).reshape(scores.shape[:-1])
