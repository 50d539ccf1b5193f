"""explain: a regression tree over scenario parameters recovers a known low-F3 region."""

import numpy as np
import pytest

from study.errors import StudyError
from study.explain import ScenarioTable, fit_tree, scenario_table
from study.schema import SCENARIO_FEATURES


def _table(f3_of, n=200, seed=0):
    rng = np.random.default_rng(seed)
    x = np.column_stack(
        [
            rng.integers(0, 3, n),
            rng.integers(0, 4, n),
            rng.uniform(-10, 10, n),
            rng.uniform(-10, 10, n),
        ]
    ).astype(float)
    f3 = f3_of(x) + rng.normal(0, 0.02, n)
    return ScenarioTable(SCENARIO_FEATURES, x, f3)


def test_tree_recovers_a_threshold_on_start_heading_error():
    exp = fit_tree(_table(lambda x: np.where(x[:, 3] > 4.0, 0.3, 0.9)))
    worst = exp.leaves[0]
    assert worst.mean_f3 == pytest.approx(0.3, abs=0.05)
    assert len(worst.rule) == 1 and worst.rule[0].startswith("start_he_deg > ")
    assert float(worst.rule[0].split("> ")[1]) == pytest.approx(4.0, abs=0.5)
    assert exp.r2 > 0.9
    assert exp.cv_folds == 10


def test_tree_names_categories_in_rules_of_a_night_and_cloud_region():
    # Night (2) with high cloud (3) is the hard region.
    exp = fit_tree(_table(lambda x: np.where((x[:, 0] == 2) & (x[:, 1] == 3), 0.2, 0.95), n=400))
    worst = exp.leaves[0]
    assert worst.mean_f3 == pytest.approx(0.2, abs=0.05)
    assert set(worst.rule) == {"period in {night}", "cloud in {high}"}
    assert "R^2" in exp.format()


def _rows(episode, tp, fp, fn, model="tft", period=0):
    return {"model": model, "target": "cte", "horizon": "3", "context_multiplier": "3",
            "episode": str(episode), "period": str(period), "cloud": "1", "start_cte_m": "0.5",
            "start_he_deg": "2.0", "tp_0.995": str(tp), "fp_0.995": str(fp), "fn_0.995": str(fn)}  # fmt: skip


def test_per_scenario_f3_pools_repetitions_and_drops_undefined_scenarios():
    rows = [_rows(0, 2, 0, 2), _rows(0, 2, 0, 0), _rows(1, 0, 0, 0), _rows(2, 0, 5, 0),
            _rows(3, 9, 9, 9, model="mqcnn")]  # fmt: skip
    t = scenario_table(rows, "tft", "cte", 3, 3, 0.995)
    # episode 0: tp 4 fn 2 -> F3 = 10*4 / (10*4 + 9*2) ; episode 1 undefined ; episode 2 only FP -> 0
    assert t.f3.tolist() == pytest.approx([40 / 58, 0.0])
    assert t.dropped == 1 and t.x.shape == (2, 4)


def test_too_few_scenarios_is_a_clear_error():
    with pytest.raises(StudyError, match="at least 4 scenarios"):
        fit_tree(ScenarioTable(SCENARIO_FEATURES, np.zeros((3, 4)), np.zeros(3)))
