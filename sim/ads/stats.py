"""Summary statistics of an ADS dataset beside the study's (`companion dataset stats`).

The study's ADS dataset: 175 episodes, mean duration 17.5 s, 33.7 % of the episodes with a
violation (|cte| >= 5 m) in their test part (the last 20 % of the steps, the per-series split
of models/windowing.py). An episode's duration is its number of 1 s steps times the step
(``mean_duration_s``: an episode of 15 steps lasts 15 s, the study's 15 s minimum);
``mean_span_s`` is first-to-last sample, one step less.
"""

from __future__ import annotations

import numpy as np

from companion.scenario import Weather
from models.dataset import Dataset
from sim.stats import TEST_START_FRACTION

STUDY = {"episodes": 175, "mean_duration_s": 17.5, "frac_cte_violation_test": 0.337}
TOLERANCE = 0.20  # issue 13: within 20 % of each


def _violation_test(ds: Dataset) -> np.ndarray:
    off = ds.offsets
    y = ds.columns["y_cte_m"]
    out = np.zeros(ds.n_episodes, bool)
    for i in range(ds.n_episodes):
        a, b = int(off[i]), int(off[i + 1])
        out[i] = bool(np.any(y[a + int(round(TEST_START_FRACTION * (b - a))) : b] >= 0.0))
    return out


def ads_stats(ds: Dataset) -> dict:
    """JSON-ready summary with the study's values and the relative differences."""
    c = ds.columns
    off = ds.offsets
    lens = np.diff(off)
    viol = _violation_test(ds)
    first = off[:-1]
    weather = c["weather"][first]
    err = c["sa_est_deg"].astype(np.float64) - c["sa_ideal_deg"]
    by_weather = {}
    for w in Weather:
        m = weather == int(w)
        rows = c["weather"] == int(w)
        by_weather[w.name.lower()] = {
            "episodes": int(m.sum()),
            "frac_cte_violation_test": float(viol[m].mean()) if m.any() else None,
            "steer_err_sd_deg": float(np.std(err[rows])) if rows.any() else None,
        }
    ours = {
        "episodes": int(ds.n_episodes),
        "mean_duration_s": float(np.mean(lens) * ds.dt_s),
        "frac_cte_violation_test": float(viol.mean()),
    }
    compare = {
        k: {
            "ours": ours[k],
            "study": STUDY[k],
            "rel_diff": (ours[k] - STUDY[k]) / STUDY[k],
            "within_20pct": abs(ours[k] - STUDY[k]) <= TOLERANCE * STUDY[k],
        }
        for k in STUDY
    }
    gen = ds.generator
    return {
        "case": "ads",
        **ours,
        "rows": int(len(c["episode"])),
        "dt_s": float(ds.dt_s),
        "seed": ds.seed,
        "mean_span_s": float(np.mean(lens - 1) * ds.dt_s),
        "min_duration_s": float(np.min(lens) * ds.dt_s),
        "max_duration_s": float(np.max(lens) * ds.dt_s),
        "frac_cte_violation_any": float(
            np.mean(
                [np.any(c["y_cte_m"][a:b] >= 0) for a, b in zip(off[:-1], off[1:], strict=True)]
            )
        ),
        "runs": gen.get("runs"),
        "resets": gen.get("resets"),
        "design": gen.get("design"),
        "by_weather": by_weather,
        # Only the study's own design (31 one-lap runs) is comparable with its numbers.
        "vs_study": compare if gen.get("design") == "study" else None,
    }
