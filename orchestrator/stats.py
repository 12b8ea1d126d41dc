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
