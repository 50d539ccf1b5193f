"""Event-level alarm metrics (models/alarm_events.py) on hand-made timelines."""

import pytest

from models.alarm_events import Timeline, alarm_event_metrics, intervals, poisson_rate_ci95


def test_intervals_end_at_the_next_sample_or_the_run_end():
    t = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    f = [False, True, True, False, True, True]
    assert intervals(t, f) == [(1.0, 3.0), (4.0, 5.0)]
    assert intervals(t, f, end_s=5.5) == [(1.0, 3.0), (4.0, 5.5)]
    assert intervals([], []) == []
    with pytest.raises(ValueError):
        intervals([0.0, 1.0], [True])


def test_warning_followed_only_by_a_violation_within_the_horizon_after_it_ends():
    h = 3.0
    tl = Timeline(
        100.0,
        warnings={"cte": [(10.0, 12.0), (40.0, 41.0), (70.0, 71.0)]},
        violations={"cte": [(14.9, 16.0), (44.5, 45.0)]},
    )
    m = alarm_event_metrics([tl], {"cte": h})["cte"]
    # 10-12 is followed (14.9 <= 12 + 3); 40-41: 44.5 > 44, not followed; 70-71: nothing
    assert m.warnings == 3 and m.warnings_followed == 1 and m.false_warnings == 2
    assert m.share_followed == pytest.approx(1 / 3)
    assert m.median_warning_duration_s == pytest.approx(1.0)
    # onset 14.9: warning 10-12 ended 2.9 s before (< h): warned, lead 4.9 s;
    # onset 44.5: warning 40-41 ended 3.5 s before: missed
    assert m.violations == 2 and m.violations_warned == 1
    assert m.lead_times_s == pytest.approx((4.9,))
    assert not tl.nominal and m.nominal_warnings == 0 and m.nominal_hours == 0.0


def test_warnings_per_nominal_hour_counts_only_runs_without_any_violation():
    nominal = Timeline(1800.0, warnings={"he": [(5.0, 9.0), (100.0, 101.0)]})
    # violated on cte only: its he warnings are not nominal ones
    other = Timeline(1800.0, {"he": [(1.0, 2.0)]}, {"cte": [(50.0, 60.0)]})
    m = alarm_event_metrics([nominal, other], {"cte": 5.0, "he": 3.0})
    he = m["he"]
    assert he.nominal_runs == 1 and he.nominal_hours == pytest.approx(0.5)
    assert he.nominal_warnings == 2 and he.warnings_per_nominal_hour == pytest.approx(4.0)
    assert he.false_warnings_per_hour == pytest.approx(3.0)  # 3 false in 1 h
    assert m["cte"].warnings == 0 and m["cte"].share_followed is None
    j = he.to_json()
    assert j["warnings_per_nominal_hour"] == 4.0 and j["median_warning_duration_s"] == 1.0
    lo, hi = j["warnings_per_nominal_hour_ci95"]
    assert lo < 4.0 < hi


def test_violation_on_at_the_start_has_no_onset_to_warn():
    tl = Timeline(50.0, {"cte": [(0.0, 2.0)]}, {"cte": [(0.0, 3.0)]})
    m = alarm_event_metrics([tl], 5.0)["cte"]
    assert m.violations == 0 and m.warnings_followed == 1


def test_garwood_interval_zero_events_one_hour():
    assert poisson_rate_ci95(0, 1.0) == [0.0, 3.689]
    assert poisson_rate_ci95(3, 0.0) is None


def test_bad_horizon_is_refused():
    with pytest.raises(ValueError, match="horizon_s"):
        alarm_event_metrics([Timeline(1.0)], {"cte": float("nan")})
