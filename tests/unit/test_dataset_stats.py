"""Dataset statistics: test-part violations and open-loop estimator error."""

import numpy as np
import pytest

from models.dataset import COLUMNS, Dataset
from sim.stats import dataset_stats, violation_flags


def _dataset(y_cte_per_episode, y_he_per_episode, period=(0, 1)):
    cols = {name: [] for name, _ in COLUMNS}
    rng = np.random.default_rng(0)
    for e, (yc, yh) in enumerate(zip(y_cte_per_episode, y_he_per_episode, strict=True)):
        n = len(yc)
        act_c = np.asarray(yc) + 5.0
        act_h = np.asarray(yh) + 5.0
        err_c = rng.normal(0, 1.0, n)
        err_h = -0.5 * err_c + rng.normal(0, 1.0, n)
        vals = {
            "episode": np.full(n, e),
            "t_s": np.arange(n, dtype=float),
            "period": np.full(n, period[e]),
            "cloud": np.zeros(n),
            "start_cte_m": np.zeros(n),
            "start_he_deg": np.zeros(n),
            "cte_est_m": act_c + err_c,
            "he_est_deg": act_h + err_h,
            "cte_act_m": act_c,
            "he_act_deg": act_h,
            "y_cte_m": np.asarray(yc),
            "y_he_deg": np.asarray(yh),
            "lat_deg": np.zeros(n),
            "lon_deg": np.zeros(n),
            "heading_deg": np.zeros(n),
            "speed_mps": np.full(n, 5.0),
        }
        for k, v in vals.items():
            cols[k].append(v)
    return Dataset({k: np.concatenate(cols[k]).astype(t) for k, t in COLUMNS}, 1.0, 0)


def test_only_violations_in_the_last_20_percent_count_as_test_violations():
    n = 100
    early = -np.ones(n)
    early[50] = 0.5  # violation in the training part only
    late = -np.ones(n)
    late[80] = 0.0  # y = 0 is a violation; step 80 is the first test step
    ds = _dataset([early, late], [-np.ones(n), -np.ones(n)])
    cte, he = violation_flags(ds)
    assert cte.tolist() == [False, True] and he.tolist() == [False, False]
    st = dataset_stats(ds)
    assert st["frac_cte_violation_test"] == 0.5
    assert st["frac_cte_violation_any"] == 1.0
    assert st["mean_duration_s"] == 99.0 and st["dt_s"] == 1.0 and st["episodes"] == 2


def test_estimator_error_statistics_per_period():
    n = 4000
    ds = _dataset([-np.ones(n), -np.ones(n)], [-np.ones(n), -np.ones(n)])
    st = dataset_stats(ds)
    m = st["estimator_error"]["morning"]
    assert m["cte_err_sd_m"] == pytest.approx(1.0, abs=0.05)
    assert m["err_corr"] == pytest.approx(-0.5 / np.sqrt(1.25), abs=0.05)
    assert st["estimator_error"]["night"]["steps"] == 0
    assert st["estimator_error"]["night"]["cte_err_sd_m"] is None
    assert set(st["estimator_error"]) == {"morning", "afternoon", "night"}
