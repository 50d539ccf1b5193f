"""Latin hypercube scenario sampling."""

import math

import numpy as np
import pytest

from sim.errors import SimError
from sim.scenarios import lhs_unit, sample_scenarios


def test_each_stratum_of_each_dimension_is_hit_exactly_once():
    n = 97
    u = lhs_unit(n, seed=3)
    for d in range(u.shape[1]):
        strata = np.floor(u[:, d] * n).astype(int)
        assert sorted(strata) == list(range(n))


def test_categories_are_balanced_and_ranges_respected():
    sc = sample_scenarios(120, seed=4)
    periods = np.bincount([int(s.period) for s in sc], minlength=3)
    clouds = np.bincount([int(s.cloud) for s in sc], minlength=4)
    assert periods.tolist() == [40, 40, 40]
    assert clouds.tolist() == [30, 30, 30, 30]
    assert all(abs(math.degrees(s.start_he_rad)) <= 10.0 for s in sc)
    assert all(abs(s.start_cte_m) <= 8.0 for s in sc)
    # Continuous dimensions stratified too: one start cte per 16 m / 120 bin.
    bins = np.floor((np.array([s.start_cte_m for s in sc]) + 8.0) / 16.0 * 120).astype(int)
    assert len(set(bins.tolist())) == 120


def test_sampling_is_deterministic_for_a_seed():
    assert sample_scenarios(10, 1) == sample_scenarios(10, 1)
    assert sample_scenarios(10, 1) != sample_scenarios(10, 2)


def test_zero_scenarios_is_rejected():
    with pytest.raises(SimError, match="expected >= 1"):
        sample_scenarios(0, 0)
