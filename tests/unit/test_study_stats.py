"""Study statistics against scipy and hand-computed values."""

import math

import numpy as np
import pytest
from scipy import stats

from study.stats import (
    compare,
    effect_size_label,
    f_beta,
    f_beta_counts,
    mean_ci,
    vargha_delaney_a12,
)


def test_mean_ci_half_width_is_t_times_standard_error_by_hand():
    # mean 3, sample sd sqrt(2.5), sem sqrt(0.5), t(0.975, 4) = 2.776445
    m = mean_ci([1, 2, 3, 4, 5])
    assert m.mean == pytest.approx(3.0)
    assert m.half_width == pytest.approx(2.776445 * math.sqrt(0.5), rel=1e-5)
    assert m.n == 5


def test_mean_ci_matches_scipy_t_interval():
    x = np.random.default_rng(0).normal(2.0, 0.5, size=30)
    lo, hi = stats.t.interval(0.95, df=29, loc=x.mean(), scale=stats.sem(x))
    m = mean_ci(x)
    assert m.mean - m.half_width == pytest.approx(lo)
    assert m.mean + m.half_width == pytest.approx(hi)


def test_mean_ci_single_value_has_no_interval_and_nans_are_dropped():
    assert math.isnan(mean_ci([0.4]).half_width)
    assert mean_ci([0.4, math.nan]).mean == pytest.approx(0.4)
    assert math.isnan(mean_ci([]).mean)


def test_a12_counts_wins_and_half_ties_by_hand():
    # a=[1,2,3] vs b=[1,1,1]: 3 ties (1.5) + 6 wins = 7.5 of 9 pairs
    assert vargha_delaney_a12([1, 2, 3], [1, 1, 1]) == pytest.approx(7.5 / 9)
    assert vargha_delaney_a12([5, 6], [1, 2]) == 1.0
    assert vargha_delaney_a12([1, 2], [5, 6]) == 0.0
    assert vargha_delaney_a12([1, 2], [1, 2]) == 0.5


def test_a12_is_complementary_and_equals_u_over_mn():
    rng = np.random.default_rng(1)
    a, b = rng.integers(0, 5, 12), rng.integers(1, 6, 9)
    assert vargha_delaney_a12(a, b) + vargha_delaney_a12(b, a) == pytest.approx(1.0)
    u = stats.mannwhitneyu(a, b, alternative="two-sided").statistic
    assert vargha_delaney_a12(a, b) == pytest.approx(u / (len(a) * len(b)))


def test_compare_p_value_matches_scipy_two_sided():
    rng = np.random.default_rng(2)
    a, b = rng.normal(0, 1, 30), rng.normal(0.8, 1, 30)
    res = compare(a, b)
    ref = stats.mannwhitneyu(a, b, alternative="two-sided")
    assert res.p_value == pytest.approx(ref.pvalue)
    assert res.u == pytest.approx(ref.statistic)
    assert res.a12 < 0.5


def test_compare_of_identical_constant_samples_is_no_difference():
    res = compare([0.9, 0.9, 0.9], [0.9, 0.9])
    assert res.p_value == 1.0
    assert res.a12 == 0.5


def test_perfect_separation_of_30_runs_gives_the_papers_smallest_p():
    # The paper's 3.02e-11 is the two-sided asymptotic p of 30 vs 30 fully separated runs.
    res = compare(np.arange(30) + 100.0, np.arange(30))
    assert res.p_value == pytest.approx(3.02e-11, rel=0.01)
    assert res.a12 == 1.0


@pytest.mark.parametrize(
    ("a12", "label"),
    [(0.5, "negligible"), (0.6, "small"), (0.38, "small"), (0.65, "medium"), (0.2, "large")],
)
def test_effect_size_thresholds_are_vargha_delaneys(a12, label):
    assert effect_size_label(a12) == label


def test_f3_weights_recall_nine_times_precision():
    assert f_beta(0.5, 1.0) == pytest.approx(10 * 0.5 / (9 * 0.5 + 1.0))
    # tp=8 fp=8 fn=0 -> P=0.5, R=1
    assert f_beta_counts(8, 8, 0) == pytest.approx(f_beta(0.5, 1.0))
    assert f_beta_counts(0, 3, 0) == 0.0
    assert math.isnan(f_beta_counts(0, 0, 0))
