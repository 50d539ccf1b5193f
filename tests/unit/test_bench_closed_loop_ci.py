"""The closed-loop bench's confidence intervals (bench/closed_loop.py): Garwood for the
false-intervention rate, Wilson for the prevented shares, against hand-computed values."""

import math

import pytest

from bench.closed_loop import poisson_rate_ci95, wilson_ci95


def _poisson_cdf(k: int, mu: float) -> float:
    return sum(math.exp(-mu) * mu**i / math.factorial(i) for i in range(k + 1))


def test_zero_events_in_one_hour_has_upper_bound_minus_ln_0025():
    lo, hi = poisson_rate_ci95(0, 1.0)
    assert lo == 0.0
    assert hi == pytest.approx(-math.log(0.025), abs=1e-3)  # 3.689 per hour


def test_rate_bounds_scale_inversely_with_exposure_hours():
    assert poisson_rate_ci95(0, 2.0)[1] == pytest.approx(3.689 / 2.0, abs=1e-3)
    lo4, hi4 = poisson_rate_ci95(3, 4.0)
    lo1, hi1 = poisson_rate_ci95(3, 1.0)
    assert lo4 == pytest.approx(lo1 / 4.0, abs=2e-3) and hi4 == pytest.approx(hi1 / 4.0, abs=2e-3)


def test_garwood_bounds_leave_2_5_percent_in_each_poisson_tail():
    # One event in 1 h: lower = -ln(0.975) = 0.0253; upper solves e^-mu (1 + mu) = 0.025.
    lo, hi = poisson_rate_ci95(1, 1.0)
    assert lo == pytest.approx(-math.log(0.975), abs=1e-3)
    assert hi == pytest.approx(5.572, abs=1e-3)
    for k in (1, 2, 5):
        lo, hi = poisson_rate_ci95(k, 1.0)
        assert 1.0 - _poisson_cdf(k - 1, lo) == pytest.approx(0.025, abs=1e-3)
        assert _poisson_cdf(k, hi) == pytest.approx(0.025, abs=1e-3)


def test_rate_interval_is_none_without_exposure():
    assert poisson_rate_ci95(0, 0.0) is None


def test_wilson_interval_matches_hand_computed_cases():
    # 5/10: 0.5 +- 1.96 * sqrt(0.025 + 1.96^2 / 400) / (1 + 1.96^2 / 10) = [0.237, 0.763].
    assert wilson_ci95(5, 10) == pytest.approx([0.237, 0.763], abs=1e-3)
    # 0/10: upper = (z^2 / n) / (1 + z^2 / n) = 0.278; 10/10 mirrors it.
    assert wilson_ci95(0, 10) == pytest.approx([0.0, 0.278], abs=1e-3)
    assert wilson_ci95(10, 10) == pytest.approx([0.722, 1.0], abs=1e-3)


def test_wilson_interval_is_none_without_trials():
    assert wilson_ci95(0, 0) is None


def _row(off_v, first_t, on_v):
    return {
        "off_cte_violation_s": off_v,
        "on_cte_violation_s": on_v,
        "first_request": None if first_t is None else [first_t, "cte"],
    }


def test_prevented_early_counts_only_prevented_violations_answered_over_10s_before():
    """Rule: a prevented violation whose first action came > 10 s before it is 'early'; one
    acted on 10 s or less before, one not prevented, one without action, and one before the
    forecastable time are not."""
    from bench.closed_loop import prevented_early

    rows = [
        _row(100.0, 20.0, None),  # stopped 80 s before: early
        _row(100.0, 95.0, None),  # timely
        _row(100.0, 90.0, None),  # exactly 10 s: timely
        _row(100.0, 20.0, 130.0),  # not prevented
        _row(100.0, None, None),  # no action at all
        _row(5.0, 0.0, None),  # before the forecastable time (10 s)
        _row(None, 20.0, None),  # nominal run
    ]
    assert prevented_early(rows, "cte", 10.0) == 1


def test_timeline_warning_lasts_from_first_breach_alert_to_its_clear_or_the_run_end():
    from bench.closed_loop import timeline
    from harness.sim_driver import AlertRecord

    class Run:
        duration_s = 100.0
        cte_violations = ((20.0, 22.0),)
        he_violations = ()
        alerts = (
            AlertRecord(10.0, 4, "predicted_violation", "cte", ""),
            AlertRecord(11.0, 2, "escalation", "cte", ""),  # same warning, escalated
            AlertRecord(15.0, 6, "clear", "cte", ""),
            AlertRecord(30.0, 6, "episode", None, ""),
            AlertRecord(90.0, 4, "predicted_violation", "he", ""),  # never cleared
        )

    tl = timeline(Run())
    assert tl.warnings == {"cte": [(10.0, 15.0)], "he": [(90.0, 100.0)]}
    assert tl.violations == {"cte": [(20.0, 22.0)], "he": []} and not tl.nominal
