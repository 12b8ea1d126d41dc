"""Summary statistics over repetitions: mean, spread and a 95% interval (Student t)."""

from __future__ import annotations

import math

import numpy as np

# two-sided 95% Student t quantiles for 1..30 degrees of freedom; 1.96 beyond
_T975 = (
    12.706,
    4.303,
    3.182,
    2.776,
    2.571,
    2.447,
    2.365,
    2.306,
    2.262,
    2.228,
    2.201,
    2.179,
    2.160,
    2.145,
    2.131,
    2.120,
    2.110,
    2.101,
    2.093,
    2.086,
    2.080,
    2.074,
    2.069,
    2.064,
    2.060,
    2.056,
    2.052,
    2.048,
    2.045,
    2.042,
)


def t975(dof: int) -> float:
    """The 0.975 quantile of Student's t with ``dof`` degrees of freedom."""
    if dof < 1:
        return math.nan
    if dof <= len(_T975):
        return _T975[dof - 1]
    if dof <= 60:
        return 2.000 + (2.042 - 2.000) * (60 - dof) / 30
    return 1.96 + (2.000 - 1.96) * 60 / dof


def summarize(values) -> dict:
    """``{"mean", "std", "ci95": [lo, hi], "min", "max", "n"}`` of a 1-D sample."""
    x = np.asarray(values, dtype=np.float64)
    n = x.size
    if n == 0:
        return {"mean": None, "std": None, "ci95": [None, None], "min": None, "max": None, "n": 0}
    mean = float(x.mean())
    std = float(x.std(ddof=1)) if n > 1 else 0.0
    half = t975(n - 1) * std / math.sqrt(n) if n > 1 else 0.0
    return {
        "mean": mean,
        "std": std,
        "ci95": [mean - half, mean + half],
        "min": float(x.min()),
        "max": float(x.max()),
        "n": n,
    }


def contrast(samples, weights) -> dict:
    """``sum(w_i * mean_i)`` over independent samples, with a 95% Welch-Satterthwaite interval.

    ``weights`` (1, -1) give the Welch difference of two means; (1, -1, -1, 1) a
    difference of differences. ``{"estimate", "ci95": [lo, hi], "dof", "significant"}``;
    ``significant`` is whether the interval excludes 0. The fractional degrees of
    freedom are rounded down (a slightly wider, conservative interval). A sample
    of fewer than 2 values gives no interval (None).
    """
    parts = [np.asarray(s, dtype=np.float64) for s in samples]
    if len(parts) != len(weights) or any(p.size == 0 for p in parts):
        raise ValueError(f"need one non-empty sample per weight: {len(parts)} vs {len(weights)}")
    estimate = float(sum(w * p.mean() for w, p in zip(weights, parts, strict=True)))
    if any(p.size < 2 for p in parts):
        return {"estimate": estimate, "ci95": [None, None], "dof": None, "significant": None}
    terms = [w * w * p.var(ddof=1) / p.size for w, p in zip(weights, parts, strict=True)]
    var = float(sum(terms))
    if var == 0:
        exact = {"estimate": estimate, "ci95": [estimate, estimate], "dof": math.inf}
        return {**exact, "significant": estimate != 0}
    dof = float(var * var) / sum(t * t / (p.size - 1) for t, p in zip(terms, parts, strict=True))
    half = t975(max(1, math.floor(dof))) * math.sqrt(var)
    lo, hi = estimate - half, estimate + half
    return {"estimate": estimate, "ci95": [lo, hi], "dof": dof, "significant": lo > 0 or hi < 0}


def welch(a, b) -> dict:
    """The difference of means ``mean(b) - mean(a)`` with its 95% Welch interval."""
    return contrast([b, a], (1, -1))


def proportion(successes: int, n: int) -> dict:
    """A fraction with its 95% Wilson score interval."""
    if n <= 0:
        return {"estimate": None, "ci95": [None, None], "n": 0}
    z, p = 1.96, successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return {"estimate": p, "ci95": [max(0.0, centre - half), min(1.0, centre + half)], "n": n}
