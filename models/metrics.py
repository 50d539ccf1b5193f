"""Forecast and violation metrics of the study: q-Risk, confusion counts, F3, lead time.

All functions are pure numpy. Shapes: N windows, h horizon, Q quantiles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def quantile_loss(y: np.ndarray, y_hat: np.ndarray, q: float) -> np.ndarray:
    """QL(y, y_hat, q) = q (y - y_hat)_+ + (1 - q)(y_hat - y)_+, elementwise."""
    d = y - y_hat
    return q * np.maximum(d, 0.0) + (1.0 - q) * np.maximum(-d, 0.0)


def q_risk(y: np.ndarray, y_hat: np.ndarray, q: float) -> float:
    """Normalised q-Risk = 2 sum QL(y, y_hat, q) / sum |y| over all windows and steps.

    ``y`` (N, h) actual metric, ``y_hat`` (N, h) forecast of quantile ``q``.
    """
    denom = float(np.abs(y).astype(np.float64).sum())
    num = 2.0 * float(quantile_loss(y.astype(np.float64), y_hat.astype(np.float64), q).sum())
    return num / denom if denom > 0 else float("nan")


@dataclass(frozen=True)
class ViolationMetrics:
    """Window-level confusion of "violation within the horizon" and its summaries.

    ``lead_time_s``: median over violation onsets of the time from the first warning to the
    onset (None when no onset was warned); ``n_onsets`` / ``n_warned_onsets`` count them.
    ``margin``: the reactive baseline's alarm margin (target units), else None.
    """

    tp: int
    fp: int
    fn: int
    tn: int
    precision: float
    recall: float
    f3: float
    lead_time_s: float | None
    n_onsets: int
    n_warned_onsets: int
    margin: float | None = None

    def to_json(self) -> dict:
        d = {
            "tp": self.tp,
            "fp": self.fp,
            "fn": self.fn,
            "tn": self.tn,
            "precision": round(self.precision, 6),
            "recall": round(self.recall, 6),
            "f3": round(self.f3, 6),
            "lead_time_s": None if self.lead_time_s is None else round(self.lead_time_s, 6),
            "n_onsets": self.n_onsets,
            "n_warned_onsets": self.n_warned_onsets,
        }
        if self.margin is not None:
            d["margin"] = round(self.margin, 6)
        return d


def f_beta(precision: float, recall: float, beta: float = 3.0) -> float:
    """F_beta; F3 = 10 P R / (9 P + R). 0 when both are 0."""
    b2 = beta * beta
    denom = b2 * precision + recall
    return (1 + b2) * precision * recall / denom if denom > 0 else 0.0


def confusion(pred: np.ndarray, actual: np.ndarray) -> tuple[int, int, int, int]:
    """(tp, fp, fn, tn) of boolean arrays (N,)."""
    pred, actual = np.asarray(pred, bool), np.asarray(actual, bool)
    tp = int(np.sum(pred & actual))
    fp = int(np.sum(pred & ~actual))
    fn = int(np.sum(~pred & actual))
    tn = int(np.sum(~pred & ~actual))
    return tp, fp, fn, tn


def lead_times(
    warn: np.ndarray,
    y_now: np.ndarray,
    y_next: np.ndarray,
    episode: np.ndarray,
    origin: np.ndarray,
    dt_s: float,
) -> tuple[list[float], int]:
    """Lead time of each violation onset, in seconds, and the number of onsets.

    Windows are ordered by (episode, origin), stride 1. An onset is at step s = t + 1 where the
    window with origin t has y[t] < 0 <= y[t+1] (``y_now``, ``y_next``: shape (N,)). Its lead time
    is s minus the origin of the first warning of the uninterrupted run of warnings that ends at
    t; an onset whose origin t carries no warning is missed (no lead time).
    """
    warn = np.asarray(warn, bool)
    onset = (y_now < 0) & (y_next >= 0)
    idx = np.flatnonzero(onset)
    # run-length of consecutive warnings ending at each window (same episode, consecutive origin)
    contiguous = np.r_[False, (episode[1:] == episode[:-1]) & (origin[1:] == origin[:-1] + 1)]
    prev_warn = np.r_[False, warn[:-1]]
    start = warn & ~(contiguous & prev_warn)
    run = np.zeros(len(warn), np.int64)
    if warn.any():
        run_id = np.cumsum(start)
        start_pos = np.flatnonzero(start)
        pos = np.arange(len(warn))
        run[warn] = pos[warn] - start_pos[run_id[warn] - 1] + 1
    times = [float(run[i]) * dt_s for i in idx if run[i] > 0]
    return times, int(len(idx))


def violation_metrics(
    pred: np.ndarray,
    actual: np.ndarray,
    warn: np.ndarray,
    y_now: np.ndarray,
    y_next: np.ndarray,
    episode: np.ndarray,
    origin: np.ndarray,
    dt_s: float,
    margin: float | None = None,
) -> ViolationMetrics:
    """Confusion, precision, recall, F3 of ``pred`` vs ``actual`` and lead times of ``warn``."""
    tp, fp, fn, tn = confusion(pred, actual)
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    times, n_onsets = lead_times(warn, y_now, y_next, episode, origin, dt_s)
    lead = float(np.median(times)) if times else None
    return ViolationMetrics(
        tp,
        fp,
        fn,
        tn,
        precision,
        recall,
        f_beta(precision, recall),
        lead,
        n_onsets,
        len(times),
        margin,
    )
