"""Small synthetic datasets in the dataset schema, for tests and examples (never for the product).

Episodes are smooth AR(2) wanderings of cte (m) and he (deg) around the centreline with
occasional drifts past the 5 m / 5 deg thresholds; the learned component's estimates are the
truth plus noise. Deterministic in ``seed``.
"""

from __future__ import annotations

import numpy as np


def make_dataset(n_episodes: int = 8, n_steps: int = 60, seed: int = 0, dt_s: float = 1.0):
    """A ``models.dataset.Dataset`` of ``n_episodes`` x ``n_steps`` rows."""
    from models.dataset import CTE_THRESHOLD_M, HE_THRESHOLD_DEG, Dataset

    rng = np.random.default_rng(seed)
    rows: dict[str, list[np.ndarray]] = {}
    for e in range(n_episodes):
        start_cte, start_he = rng.uniform(-6, 6), rng.uniform(-6, 6)
        drift = rng.normal(0, 0.08)
        cte, he = np.zeros(n_steps), np.zeros(n_steps)
        cte[0], he[0] = start_cte, start_he
        v = 0.0
        for t in range(1, n_steps):
            v = 0.8 * v + drift + rng.normal(0, 0.15) - 0.02 * cte[t - 1]
            cte[t] = cte[t - 1] + v
            he[t] = 0.9 * he[t - 1] + 3.0 * v + rng.normal(0, 0.3)
        cols = {
            "episode": np.full(n_steps, e, np.int32),
            "t_s": np.arange(n_steps) * dt_s,
            "period": np.full(n_steps, rng.integers(0, 3), np.int8),
            "cloud": np.full(n_steps, rng.integers(0, 4), np.int8),
            "start_cte_m": np.full(n_steps, start_cte, np.float32),
            "start_he_deg": np.full(n_steps, start_he, np.float32),
            "cte_est_m": (cte + rng.normal(0, 0.3, n_steps)).astype(np.float32),
            "he_est_deg": (he + rng.normal(0, 0.5, n_steps)).astype(np.float32),
            "cte_act_m": cte.astype(np.float32),
            "he_act_deg": he.astype(np.float32),
            "y_cte_m": (np.abs(cte) - CTE_THRESHOLD_M).astype(np.float32),
            "y_he_deg": (np.abs(he) - HE_THRESHOLD_DEG).astype(np.float32),
            "lat_deg": np.full(n_steps, 40.0),
            "lon_deg": np.full(n_steps, -88.0),
            "heading_deg": np.full(n_steps, 90.0, np.float32),
            "speed_mps": np.full(n_steps, 5.0, np.float32),
        }
        for k, v_ in cols.items():
            rows.setdefault(k, []).append(v_)
    columns = {k: np.concatenate(v_) for k, v_ in rows.items()}
    columns["t_s"] = columns["t_s"].astype(np.float64)
    return Dataset(columns, dt_s, seed, "synthetic", {"generator": "models.synthetic"})
