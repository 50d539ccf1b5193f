"""Summary statistics of a dataset (`companion dataset stats`): the study's calibration targets.

A violation "in the test part" means y >= 0 at some step of the last 20% of the episode, the
per-series split of models/windowing.py (test = steps [round(0.8 n), n)). The estimator error
is open loop: est - act per step, pooled over the episodes of each period of day.
"""

from __future__ import annotations

import numpy as np

from companion.scenario import PeriodOfDay
from models.dataset import Dataset

TEST_START_FRACTION = 0.8  # as models/windowing.py: train 70%, validation 10%, test 20%


def _mad_sd(x: np.ndarray) -> float:
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def _error_stats(e_cte: np.ndarray, e_he: np.ndarray, lag1_groups: np.ndarray) -> dict:
    if len(e_cte) < 2:
        keys = ("cte_err_mean_m", "he_err_mean_deg", "cte_err_sd_m", "he_err_sd_deg", "err_corr")
        return {"steps": int(len(e_cte)), **dict.fromkeys(keys)}
    same = lag1_groups[1:] == lag1_groups[:-1]

    def lag1(x: np.ndarray) -> float:
        a, b = x[:-1][same], x[1:][same]
        return float(np.corrcoef(a, b)[0, 1]) if len(a) > 2 else float("nan")

    return {
        "steps": int(len(e_cte)),
        "cte_err_mean_m": float(np.mean(e_cte)),
        "he_err_mean_deg": float(np.mean(e_he)),
        "cte_err_sd_m": float(np.std(e_cte)),
        "he_err_sd_deg": float(np.std(e_he)),
        "err_corr": float(np.corrcoef(e_cte, e_he)[0, 1]),
        # Robust SDs (1.4826 MAD): the nominal error, insensitive to lock/burst failures.
        "cte_err_mad_sd_m": _mad_sd(e_cte),
        "he_err_mad_sd_deg": _mad_sd(e_he),
        "err_norm_median": float(np.median(np.hypot(e_cte, e_he))),
        "cte_err_lag1_autocorr": lag1(e_cte),
        "he_err_lag1_autocorr": lag1(e_he),
    }


def _frac_any(y: np.ndarray, off: np.ndarray) -> float:
    """Fraction of episodes with y >= 0 at any step."""
    hit = np.maximum.reduceat((y >= 0.0).astype(np.int8), off[:-1])
    return float(hit.mean())


def violation_flags(ds: Dataset) -> tuple[np.ndarray, np.ndarray]:
    """Per episode: (cte violated in test part, he violated in test part); bool (E,) each."""
    off = ds.offsets
    y_c, y_h = ds.columns["y_cte_m"], ds.columns["y_he_deg"]
    cte = np.zeros(ds.n_episodes, bool)
    he = np.zeros(ds.n_episodes, bool)
    for i in range(ds.n_episodes):
        a, b = int(off[i]), int(off[i + 1])
        t0 = a + int(round(TEST_START_FRACTION * (b - a)))
        cte[i] = bool(np.any(y_c[t0:b] >= 0.0))
        he[i] = bool(np.any(y_h[t0:b] >= 0.0))
    return cte, he


def dataset_stats(ds: Dataset) -> dict:
    """JSON-ready summary: size, durations, violation fractions, estimator error by period."""
    c = ds.columns
    off = ds.offsets
    lens = np.diff(off)
    t_last = c["t_s"][off[1:] - 1] - c["t_s"][off[:-1]]
    v_cte, v_he = violation_flags(ds)
    static = ds.static()
    period = static["period"]
    e_cte = c["cte_est_m"].astype(np.float64) - c["cte_act_m"]
    e_he = c["he_est_deg"].astype(np.float64) - c["he_act_deg"]
    row_period = c["period"]
    est: dict[str, dict] = {}
    by_period: dict[str, dict] = {}
    for p in PeriodOfDay:
        m = row_period == int(p)
        est[p.name.lower()] = _error_stats(e_cte[m], e_he[m], c["episode"][m])
        ep = period == int(p)
        by_period[p.name.lower()] = {
            "episodes": int(ep.sum()),
            "frac_cte_violation_test": float(v_cte[ep].mean()) if ep.any() else None,
            "frac_he_violation_test": float(v_he[ep].mean()) if ep.any() else None,
        }
    return {
        "episodes": int(ds.n_episodes),
        "rows": int(len(c["episode"])),
        "dt_s": float(ds.dt_s),
        "seed": ds.seed,
        "mean_duration_s": float(np.mean(t_last)),
        "min_duration_s": float(np.min(t_last)),
        "max_duration_s": float(np.max(t_last)),
        "mean_steps": float(np.mean(lens)),
        "frac_cte_violation_test": float(v_cte.mean()),
        "frac_he_violation_test": float(v_he.mean()),
        "frac_cte_violation_any": float(
            np.mean(
                [np.any(c["y_cte_m"][a:b] >= 0) for a, b in zip(off[:-1], off[1:], strict=True)]
            )
        ),
        "frac_he_violation_any": float(
            np.mean(
                [np.any(c["y_he_deg"][a:b] >= 0) for a, b in zip(off[:-1], off[1:], strict=True)]
            )
        ),
        "by_period": by_period,
        "estimator_error": est,
    }
