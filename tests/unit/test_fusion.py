"""Fusion: runway-frame Kalman filters, Mahalanobis gating of GPS glitches, coasting.

Tolerances: 0.01 m / 0.01 deg / 0.05 m / 0.2 deg are how close the filter gets to a noiseless
truth in the time given (its convergence, not rounding). 1e-6 where the answer is a value
passed through: float64 operations on values <= 1e4 (along-track metres) are off by a few
u64 * 1e4 ~ 1e-11, far inside it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.config import FusionConfig
from companion.fusion import FixOutcome, Fusion, HeadingSource
from geometry import KMWH_04

# rerun by `make test-variant` under other BLAS and SIMD kernels (Makefile)
pytestmark = pytest.mark.numerics

RW = KMWH_04
S, C = math.sin(RW.heading_rad), math.cos(RW.heading_rad)


def _fix(f: Fusion, t_s: float, along: float, cte: float, v_along: float = 5.0, v_lat: float = 0.0):
    lat, lon = RW.from_runway(along, cte)
    ve = v_along * S - C * v_lat
    vn = v_along * C + S * v_lat
    return f.on_position(int(t_s * 1e9), float(lat), float(lon), vn, ve)


def _straight(
    f: Fusion, n: int = 50, hz: float = 10.0, cte: float = 2.0, noise: float = 0.0, seed: int = 0
):
    rng = np.random.default_rng(seed)
    for i in range(n):
        t = i / hz
        _fix(f, t, 100 + 5 * t, cte + rng.normal(0, noise) if noise else cte)
        f.on_heading(int(t * 1e9), RW.heading_rad - math.radians(1.0), HeadingSource.ATTITUDE)
    return (n - 1) / hz


def test_fused_state_follows_a_clean_track_with_left_positive_cte_and_nose_left_he():
    f = Fusion(RW, FusionConfig(course_min_speed_mps=0.0))
    t = _straight(f, cte=2.0)
    s = f.state_at(int(t * 1e9))
    assert s.valid
    assert s.cte_m == pytest.approx(2.0, abs=0.01)
    # Heading 1 deg counter-clockwise of the runway: nose left, he = +1 deg.
    assert math.degrees(s.he_rad) == pytest.approx(1.0, abs=0.01)
    assert s.speed_mps == pytest.approx(5.0, abs=1e-6)
    assert s.along_m == pytest.approx(100 + 5 * t, abs=0.01)


def test_noisy_fixes_are_smoothed():
    f = Fusion(RW, FusionConfig(gps_sigma_m=0.5))
    t = _straight(f, n=100, cte=1.0, noise=0.5, seed=3)
    s = f.state_at(int(t * 1e9))
    assert abs(s.cte_m - 1.0) < 0.3
    assert math.sqrt(s.cte_var_m2) < 0.5  # better than one fix


def test_gps_glitch_is_gated_and_counted():
    f = Fusion(RW, FusionConfig())
    t = _straight(f, cte=0.0)
    out = _fix(f, t + 0.1, 100 + 5 * (t + 0.1), 30.0)  # one fix 30 m sideways
    assert out is FixOutcome.REJECTED
    assert f.rejected == 1
    s = f.state_at(int((t + 0.1) * 1e9))
    assert abs(s.cte_m) < 0.1  # the glitch did not move the estimate
    assert _fix(f, t + 0.2, 100 + 5 * (t + 0.2), 0.0) is FixOutcome.ACCEPTED


def test_repeated_rejections_reset_the_filter_to_the_measurement():
    f = Fusion(RW, FusionConfig(max_rejects=3))
    t = _straight(f, cte=0.0)
    outs = [_fix(f, t + 0.1 * k, 100 + 5 * (t + 0.1 * k), 12.0) for k in range(1, 4)]
    assert outs == [FixOutcome.REJECTED, FixOutcome.REJECTED, FixOutcome.RESET]
    assert f.resets == 1 and f.last_reset_ns == int((t + 0.3) * 1e9)
    assert f.state_at(int((t + 0.3) * 1e9)).cte_m == pytest.approx(12.0, abs=1e-6)


def test_coasting_through_a_short_dropout_grows_covariance_then_invalidates():
    cfg = FusionConfig(coast_s=2.0)
    f = Fusion(RW, cfg)
    # Drifting left at 0.5 m/s: the coasted estimate must keep drifting.
    for i in range(50):
        t = i / 10
        _fix(f, t, 100 + 5 * t, 0.5 * t, v_lat=0.5)
        f.on_heading(int(t * 1e9), RW.heading_rad, HeadingSource.ATTITUDE)
    t_last = 4.9
    s0 = f.state_at(int(t_last * 1e9))
    s1 = f.state_at(int((t_last + 1.0) * 1e9))
    assert s1.valid
    assert s1.cte_m == pytest.approx(0.5 * (t_last + 1.0), abs=0.05)
    assert s1.cte_var_m2 > s0.cte_var_m2
    s3 = f.state_at(int((t_last + 2.5) * 1e9))
    assert not s3.valid  # past coast_s without a fix


def test_lower_priority_heading_source_is_ignored_while_attitude_is_fresh():
    f = Fusion(RW, FusionConfig())
    _straight(f, n=10)
    t = int(1.0 * 1e9)
    assert f.on_heading(t, RW.heading_rad + 0.3, HeadingSource.HUD) is FixOutcome.IGNORED
    later = t + 3 * 10**9  # attitude silent for 3 s: HUD takes over
    assert f.on_heading(later, RW.heading_rad, HeadingSource.HUD) is not FixOutcome.IGNORED


def test_heading_innovation_wraps_across_north():
    rw = type(RW)("north", RW.threshold_lat_deg, RW.threshold_lon_deg, math.radians(0.5), 2000, 30)
    f = Fusion(rw, FusionConfig())
    for i in range(20):
        hdg = math.radians(359.8) if i % 2 else math.radians(0.2)
        f.on_heading(i * 10**8, hdg, HeadingSource.ATTITUDE)
    assert f.rejected == 0
    he = f._hdg.at(19 * 10**8)[0]
    assert math.degrees(he) == pytest.approx(0.5, abs=0.2)


def test_non_finite_or_out_of_order_fixes_are_ignored():
    f = Fusion(RW, FusionConfig())
    _straight(f, n=10)
    assert f.on_position(int(0.5e9), 47.2, -119.33, 0.0, 0.0) is FixOutcome.IGNORED  # older
    assert f.on_position(int(2e9), math.nan, -119.33, 0.0, 0.0) is FixOutcome.IGNORED


def test_state_before_any_fix_is_invalid():
    s = Fusion(RW, FusionConfig()).state_at(0)
    assert not s.valid and math.isnan(s.cte_m)


def test_while_moving_the_heading_is_the_course_over_ground_not_a_biased_yaw():
    """An EKF yaw 2 deg off (ArduRover SITL) does not reach the fused he while the vehicle
    rolls faster than course_min_speed_mps; at rest the yaw is all there is."""
    import math

    f = Fusion(RW, FusionConfig())
    hd = RW.heading_rad
    for i in range(50):
        t = i * 100_000_000
        lat, lon = RW.from_runway(200.0 + 0.5 * i, 0.0)
        f.on_position(t, float(lat), float(lon), 5 * math.cos(hd), 5 * math.sin(hd), None)
        f.on_heading(t + 1000, hd + math.radians(2.0), HeadingSource.ATTITUDE)
    assert abs(math.degrees(f.state_at(t).he_rad)) < 0.2
    slow = Fusion(RW, FusionConfig())
    for i in range(50):
        t = i * 100_000_000
        lat, lon = RW.from_runway(200.0, 0.0)
        slow.on_position(t, float(lat), float(lon), 0.0, 0.0, None)
        slow.on_heading(t + 1000, hd + math.radians(2.0), HeadingSource.ATTITUDE)
    assert math.degrees(slow.state_at(t).he_rad) == pytest.approx(-2.0, abs=0.2)
