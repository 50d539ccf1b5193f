"""WGS84 ellipsoid: geodetic <-> ECEF, and the angle wrap every frame uses.

All functions accept scalars or numpy arrays and broadcast. Exact on the ellipsoid; the inverse
(Bowring, refined) is sub-millimetre near the surface.
"""

from __future__ import annotations

import math

import numpy as np

A_M = 6378137.0  # WGS84 semi-major axis, m
F = 1.0 / 298.257223563  # flattening
E2 = F * (2.0 - F)  # first eccentricity squared


def wrap_angle(a_rad: np.ndarray | float) -> np.ndarray | float:
    """Wrap an angle to [-pi, pi)."""
    return (np.asarray(a_rad) + math.pi) % (2.0 * math.pi) - math.pi


def geodetic_to_ecef(lat_deg, lon_deg, alt_m):
    lat = np.radians(lat_deg)
    lon = np.radians(lon_deg)
    s, c = np.sin(lat), np.cos(lat)
    n = A_M / np.sqrt(1.0 - E2 * s * s)
    x = (n + alt_m) * c * np.cos(lon)
    y = (n + alt_m) * c * np.sin(lon)
    z = (n * (1.0 - E2) + alt_m) * s
    return x, y, z


def ecef_to_geodetic(x, y, z):
    # Bowring's method with two refinements: sub-millimetre near the surface.
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1.0 - E2))
    for _ in range(3):
        s = np.sin(lat)
        n = A_M / np.sqrt(1.0 - E2 * s * s)
        alt = p / np.cos(lat) - n
        lat = np.arctan2(z, p * (1.0 - E2 * n / (n + alt)))
    s = np.sin(lat)
    n = A_M / np.sqrt(1.0 - E2 * s * s)
    alt = p / np.cos(lat) - n
    return np.degrees(lat), np.degrees(lon), alt
