"""Runway geometry: round trips, a hand-computed point, sign conventions.

Tolerances: 0.3 m against the hand-computed local-plane point is that approximation's own
error at 1 km (not rounding). The rest is float64 rounding: a round trip through ECEF works on
coordinates of ~6.4e6 m, so each of its ~40 operations (Bowring's three refinements included)
is off by <= 4 ulp of that: 160 u64 * 6.4e6 m = 1.1e-7 m; a heading wrap is a few operations on
angles <= 2 pi: 8 u64 * 2 pi.
"""

import math

import numpy as np
import pytest
from rounding import U64

from geometry import KMWH_04, Runway, wrap_angle

# rerun by `make test-variant` under other BLAS and SIMD kernels (Makefile)
pytestmark = pytest.mark.numerics

ROUND_TRIP_M = 160 * U64 * 6.4e6
ANGLE = 8 * U64 * 2 * math.pi

A = 6378137.0
E2 = (1 / 298.257223563) * (2 - 1 / 298.257223563)


def _hand_point(along_m, left_m):
    """Local-plane point from meridian/prime-vertical radii at the threshold (sub-0.3 m at 1 km)."""
    rw = KMWH_04
    lat0 = math.radians(rw.threshold_lat_deg)
    h = rw.heading_rad
    # Down the runway is bearing h; left of it is bearing h - 90 deg.
    east = along_m * math.sin(h) + left_m * math.sin(h - math.pi / 2)
    north = along_m * math.cos(h) + left_m * math.cos(h - math.pi / 2)
    w = math.sqrt(1 - E2 * math.sin(lat0) ** 2)
    m_rad = A * (1 - E2) / w**3 + rw.elevation_m
    n_rad = A / w + rw.elevation_m
    lat = rw.threshold_lat_deg + math.degrees(north / m_rad)
    lon = rw.threshold_lon_deg + math.degrees(east / (n_rad * math.cos(lat0)))
    return lat, lon


def test_point_1000_m_down_kmwh_5_m_left_matches_hand_computation():
    lat, lon = KMWH_04.from_runway(1000.0, 5.0)
    lat_h, lon_h = _hand_point(1000.0, 5.0)
    m_per_deg = 111_200.0
    assert abs(float(lat) - lat_h) * m_per_deg < 0.3
    assert abs(float(lon) - lon_h) * m_per_deg * math.cos(math.radians(lat_h)) < 0.3
    # North-east runway: 1 km down moves the point north and east of the threshold.
    assert float(lat) > KMWH_04.threshold_lat_deg and float(lon) > KMWH_04.threshold_lon_deg


def test_left_of_centerline_is_positive_cte():
    lat_h, lon_h = _hand_point(500.0, 3.0)
    along, cte = KMWH_04.to_runway(lat_h, lon_h)
    assert along == pytest.approx(500.0, abs=0.3)
    assert cte == pytest.approx(3.0, abs=0.3)
    _, cte_r = KMWH_04.to_runway(*_hand_point(500.0, -3.0))
    assert cte_r < 0


def test_round_trip_runway_frame_to_wgs84_and_back():
    along = np.linspace(0.0, 2982.0, 25)
    cte = np.linspace(-12.0, 12.0, 25)
    lat, lon = KMWH_04.from_runway(along, cte)
    a2, c2 = KMWH_04.to_runway(lat, lon)
    assert np.max(np.abs(a2 - along)) <= ROUND_TRIP_M
    assert np.max(np.abs(c2 - cte)) <= ROUND_TRIP_M


def test_heading_error_is_positive_when_nose_points_left():
    rw = KMWH_04
    assert rw.heading_error(rw.heading_rad - 0.1) == pytest.approx(
        0.1, rel=0, abs=ANGLE
    )  # CCW of runway: left
    assert rw.heading_error(rw.heading_rad + 0.1) == pytest.approx(-0.1, rel=0, abs=ANGLE)
    for he in (-3.0, -0.2, 0.0, 0.4, 3.0):
        assert rw.heading_error(rw.heading_from_error(he)) == pytest.approx(he, rel=0, abs=ANGLE)


def test_heading_error_wraps_across_north():
    rw = Runway("N", 47.0, -119.0, math.radians(2.0), 1000.0, 20.0)
    assert rw.heading_error(math.radians(358.0)) == pytest.approx(
        math.radians(4.0), rel=0, abs=ANGLE
    )
    assert float(wrap_angle(3 * math.pi)) == pytest.approx(-math.pi, rel=0, abs=ANGLE)


def test_runway_from_endpoints_recovers_heading_and_length():
    far = KMWH_04.from_runway(KMWH_04.length_m, 0.0)
    rw = Runway.from_endpoints(
        "x",
        (KMWH_04.threshold_lat_deg, KMWH_04.threshold_lon_deg),
        (float(far[0]), float(far[1])),
        20.0,
        KMWH_04.elevation_m,
    )
    assert rw.heading_rad == pytest.approx(KMWH_04.heading_rad, abs=1e-6)
    assert rw.length_m == pytest.approx(KMWH_04.length_m, abs=0.01)
