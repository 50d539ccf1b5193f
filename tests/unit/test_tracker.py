"""Episode tracker: taxi run start/stop, period of day from UTC and sun elevation."""

from __future__ import annotations

import calendar
import math

import pytest

from companion.config import ScenarioConfig, TrackerConfig
from companion.decisions import FusedState
from companion.scenario import CloudCover, PeriodOfDay
from companion.tracker import EpisodeTracker, TrackerEvent, period_of_day, solar_position
from geometry import KMWH_04


def _utc_ns(y, mo, d, h, mi=0):
    return calendar.timegm((y, mo, d, h, mi, 0)) * 10**9


def _st(t_s, speed=5.0, along=500.0, cte=0.0, valid=True, he=0.0):
    return FusedState(int(t_s * 1e9), valid, along, cte, 0.0, he, 0.0, speed, 0.01, 1e-4)


def _tracker(**kw):
    return EpisodeTracker(KMWH_04, TrackerConfig(**kw), ScenarioConfig(cloud=CloudCover.LOW))


def test_solar_noon_elevation_at_kmwh_on_the_june_solstice():
    # Solar noon at 119.33 W is ~19:59 UTC; elevation = 90 - 47.197 + 23.44 = 66.24 deg.
    elev, tst = solar_position(
        _utc_ns(2024, 6, 21, 19, 59), KMWH_04.threshold_lat_deg, KMWH_04.threshold_lon_deg
    )
    assert elev == pytest.approx(66.24, abs=0.3)
    assert tst == pytest.approx(720.0, abs=3.0)


def test_equinox_sunrise_is_near_the_horizon():
    # 2024-03-20 at the equator, lon 0: sunrise ~06:07 UTC (equation of time ~ -7.5 min).
    elev, _ = solar_position(_utc_ns(2024, 3, 20, 6, 7), 0.0, 0.0)
    assert abs(elev) < 0.5


@pytest.mark.parametrize(
    ("hour_utc", "expected"),
    [
        (16, PeriodOfDay.MORNING),  # 08:00 local solar time
        (22, PeriodOfDay.AFTERNOON),  # 14:00
        (8, PeriodOfDay.NIGHT),  # 00:00
        (4, PeriodOfDay.AFTERNOON),  # 20:00 in June at 47 N: sun still above -6 deg
    ],
)
def test_period_of_day_from_utc_at_kmwh(hour_utc, expected):
    period, _ = period_of_day(_utc_ns(2024, 6, 21, hour_utc), 47.19689, -119.3326)
    assert period is expected


def test_civil_twilight_counts_as_night_below_minus_six_degrees():
    # 2024-12-21 at KMWH: sunset ~00:10 UTC (16:10 PST); an hour later the sun is below -6.
    period, elev = period_of_day(_utc_ns(2024, 12, 22, 1, 30), 47.19689, -119.3326)
    assert elev < -6.0 and period is PeriodOfDay.NIGHT


def test_run_starts_when_moving_on_the_runway_and_fixes_covariates():
    tr = _tracker()
    tr.on_system_time(0, _utc_ns(2024, 6, 21, 16) // 1000)
    assert tr.update(_st(0.0, speed=0.5)) is TrackerEvent.NONE  # too slow
    assert tr.update(_st(0.1, cte=15.0)) is TrackerEvent.NONE  # off the runway (half width 10)
    assert tr.update(_st(0.2, cte=1.5, he=math.radians(2.0))) is TrackerEvent.STARTED
    sc = tr.info.scenario
    assert tr.info.active and tr.info.index == 0 and tr.info.start_t_ns == int(0.2e9)
    assert sc.period is PeriodOfDay.MORNING and sc.cloud is CloudCover.LOW
    assert sc.start_cte_m == 1.5 and sc.start_he_rad == pytest.approx(math.radians(2.0))
    assert tr.info.utc_known and tr.info.sun_elevation_deg > 0


def test_run_ends_after_stop_hold_and_a_new_run_gets_a_new_index():
    tr = _tracker(stop_hold_s=2.0)
    tr.update(_st(0.0))
    assert tr.update(_st(1.0, speed=0.1)) is TrackerEvent.NONE
    assert tr.update(_st(2.5, speed=0.1)) is TrackerEvent.NONE  # 1.5 s slow
    assert tr.update(_st(3.0, speed=0.1)) is TrackerEvent.ENDED  # 2.0 s slow
    assert not tr.info.active and tr.info.scenario is None
    assert tr.update(_st(10.0)) is TrackerEvent.STARTED and tr.info.index == 1


def test_brief_slowdown_does_not_end_the_run():
    tr = _tracker(stop_hold_s=2.0)
    tr.update(_st(0.0))
    tr.update(_st(1.0, speed=0.1))
    tr.update(_st(2.0, speed=3.0))  # speeds up again
    assert tr.update(_st(3.5, speed=0.1)) is TrackerEvent.NONE
    assert tr.info.active


def test_leaving_the_runway_ends_the_run():
    tr = _tracker(lateral_margin_m=5.0)
    tr.update(_st(0.0))
    assert tr.update(_st(1.0, cte=14.0)) is TrackerEvent.NONE  # beyond edge by 4 m: still on
    assert tr.update(_st(2.0, cte=-15.5)) is TrackerEvent.ENDED


def test_unknown_utc_uses_the_configured_fallback():
    tr = EpisodeTracker(KMWH_04, TrackerConfig(), ScenarioConfig(period_fallback=PeriodOfDay.NIGHT))
    tr.update(_st(0.0))
    assert tr.info.scenario.period is PeriodOfDay.NIGHT
    assert not tr.info.utc_known and math.isnan(tr.info.sun_elevation_deg)


def test_cloud_override_applies_from_the_next_run():
    tr = _tracker(stop_hold_s=0.5)
    tr.update(_st(0.0))
    tr.set_cloud_cover(CloudCover.HIGH)
    assert tr.info.scenario.cloud is CloudCover.LOW
    tr.update(_st(1.0, speed=0.0))
    tr.update(_st(2.0, speed=0.0))
    tr.update(_st(3.0))
    assert tr.info.scenario.cloud is CloudCover.HIGH
