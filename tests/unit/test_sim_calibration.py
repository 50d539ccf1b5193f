"""The generated data look like the study's ACT dataset (issue 2 targets)."""

import pytest

from sim.generate import generate_dataset
from sim.stats import dataset_stats


@pytest.fixture(scope="module")
def stats():
    # 600 LHS scenarios: sampling SE of a fraction ~2 points, well inside the +-6 tolerance.
    return dataset_stats(generate_dataset(600, seed=0, workers=2, progress=False))


def test_violation_fractions_in_test_part_match_study(stats):
    assert stats["frac_cte_violation_test"] == pytest.approx(0.52, abs=0.06)
    assert stats["frac_he_violation_test"] == pytest.approx(0.22, abs=0.06)


def test_mean_duration_is_about_200_s(stats):
    assert stats["mean_duration_s"] == pytest.approx(200.0, abs=30.0)


def test_night_errors_several_times_worse_than_morning(stats):
    e = stats["estimator_error"]
    assert e["night"]["err_norm_median"] > 1.8 * e["morning"]["err_norm_median"]
    assert e["morning"]["err_norm_median"] < e["afternoon"]["err_norm_median"]
    assert e["morning"]["err_corr"] < -0.2
    bp = stats["by_period"]
    assert (
        bp["morning"]["frac_cte_violation_test"]
        < bp["afternoon"]["frac_cte_violation_test"]
        < bp["night"]["frac_cte_violation_test"]
    )
