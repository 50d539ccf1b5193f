"""Descriptive statistics and the two-sample comparisons the study reports.

The paper gives every metric as "mean +- half the 95% confidence interval" over repetitions,
compares two models with the Mann-Whitney U test (two-sided) and measures the effect size with
Vargha and Delaney's A12: the probability that a value drawn from A is larger than one drawn
from B, ties counting one half. A12 > 0.56 / 0.64 / 0.71 are small / medium / large effects.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class MeanCI(NamedTuple):
    """Sample mean and half-width of its confidence interval (same units as the values)."""

    mean: float
    half_width: float
    n: int


class Comparison(NamedTuple):
    """Mann-Whitney U (two-sided) and Vargha-Delaney A12 of samples ``a`` versus ``b``."""

    u: float
    p_value: float
    a12: float
    n_a: int
    n_b: int


def mean_ci(values: np.ndarray | list[float], confidence: float = 0.95) -> MeanCI:
    """Mean and half-width of the Student-t confidence interval of the mean.

    ``values``: shape (n,). NaNs are dropped first. Half-width is NaN for n < 2 (a single run has
    no interval); mean is NaN for n = 0.
    """
    from scipy import stats

    x = np.asarray(values, dtype=float)
    x = x[~np.isnan(x)]
    n = int(x.size)
    if n == 0:
        return MeanCI(math.nan, math.nan, 0)
    mean = float(x.mean())
    if n < 2:
        return MeanCI(mean, math.nan, n)
    sem = float(x.std(ddof=1)) / math.sqrt(n)
    t = float(stats.t.ppf(0.5 + confidence / 2.0, df=n - 1))
    return MeanCI(mean, t * sem, n)


def vargha_delaney_a12(a: np.ndarray | list[float], b: np.ndarray | list[float]) -> float:
    """P(A > B) + 0.5 P(A = B) over all pairs; 0.5 means no difference. NaN if a sample is empty."""
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    x = x[~np.isnan(x)]
    y = y[~np.isnan(y)]
    if x.size == 0 or y.size == 0:
        return math.nan
    diff = x[:, None] - y[None, :]
    wins = float(np.count_nonzero(diff > 0))
    ties = float(np.count_nonzero(diff == 0))
    return (wins + 0.5 * ties) / float(x.size * y.size)


def compare(a: np.ndarray | list[float], b: np.ndarray | list[float]) -> Comparison:
    """Two-sided Mann-Whitney U of ``a`` against ``b`` plus A12(a, b).

    Identical constant samples give p = 1 (no evidence of a difference) instead of scipy's NaN.
    """
    from scipy import stats

    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    x = x[~np.isnan(x)]
    y = y[~np.isnan(y)]
    if x.size == 0 or y.size == 0:
        return Comparison(math.nan, math.nan, math.nan, int(x.size), int(y.size))
    a12 = vargha_delaney_a12(x, y)
    if np.all(x == x[0]) and np.all(y == x[0]):
        return Comparison(float(x.size * y.size) / 2.0, 1.0, a12, int(x.size), int(y.size))
    res = stats.mannwhitneyu(x, y, alternative="two-sided")
    return Comparison(float(res.statistic), float(res.pvalue), a12, int(x.size), int(y.size))


def effect_size_label(a12: float) -> str:
    """Vargha-Delaney magnitude of |A12 - 0.5|: negligible, small, medium or large."""
    if math.isnan(a12):
        return "n/a"
    d = max(a12, 1.0 - a12)
    if d >= 0.71:
        return "large"
    if d >= 0.64:
        return "medium"
    if d >= 0.56:
        return "small"
    return "negligible"


def f_beta(precision: float, recall: float, beta: float = 3.0) -> float:
    """F-beta from precision and recall; F3 = 10 P R / (9 P + R). 0 when both are 0, NaN if NaN."""
    if math.isnan(precision) or math.isnan(recall):
        return math.nan
    b2 = beta * beta
    denom = b2 * precision + recall
    return 0.0 if denom == 0 else (1.0 + b2) * precision * recall / denom


def f_beta_counts(tp: int, fp: int, fn: int, beta: float = 3.0) -> float:
    """F-beta from confusion counts: (1+b^2) TP / ((1+b^2) TP + b^2 FN + FP); NaN when all are 0."""
    b2 = beta * beta
    denom = (1.0 + b2) * tp + b2 * fn + fp
    return math.nan if denom == 0 else (1.0 + b2) * tp / denom
