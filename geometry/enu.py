"""A local East-North-Up tangent plane at a reference point on the WGS84 ellipsoid.

Positions go through ECEF, so the conversion is exact on the ellipsoid; the tangent plane
itself shortens horizontal distances by about d^3 / (6 R^2) (4 micrometres at 1 km), and
points are taken at the reference elevation (the vehicles here drive on the ground).
"""

from __future__ import annotations

import math

import numpy as np

from geometry.wgs84 import A_M, E2, ecef_to_geodetic, geodetic_to_ecef


class EnuFrame:
    """ENU plane at (``lat0_deg``, ``lon0_deg``, ``alt_m``); east and north in metres."""

    __slots__ = ("lat0_deg", "lon0_deg", "alt_m", "_x0", "_y0", "_z0", "_sl", "_cl", "_so", "_co")

    def __init__(self, lat0_deg: float, lon0_deg: float, alt_m: float = 0.0) -> None:
        self.lat0_deg = float(lat0_deg)
        self.lon0_deg = float(lon0_deg)
        self.alt_m = float(alt_m)
        x0, y0, z0 = geodetic_to_ecef(self.lat0_deg, self.lon0_deg, self.alt_m)
        self._x0, self._y0, self._z0 = float(x0), float(y0), float(z0)
        lat0, lon0 = math.radians(self.lat0_deg), math.radians(self.lon0_deg)
        self._sl, self._cl = math.sin(lat0), math.cos(lat0)
        self._so, self._co = math.sin(lon0), math.cos(lon0)

    def to_enu(self, lat_deg, lon_deg):
        """WGS84 (arrays or scalars) -> (east_m, north_m) at the frame's elevation."""
        x, y, z = geodetic_to_ecef(lat_deg, lon_deg, self.alt_m)
        dx, dy, dz = x - self._x0, y - self._y0, z - self._z0
        e = -self._so * dx + self._co * dy
        n = -self._sl * self._co * dx - self._sl * self._so * dy + self._cl * dz
        return e, n

    def to_enu_scalar(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """:meth:`to_enu` for one point in plain floats (``math``, no numpy scalars): the
        per-fix path. Non-finite input gives NaN."""
        if not (math.isfinite(lat_deg) and math.isfinite(lon_deg)):
            return math.nan, math.nan
        lat = math.radians(lat_deg)
        lon = math.radians(lon_deg)
        s, c = math.sin(lat), math.cos(lat)
        nr = A_M / math.sqrt(1.0 - E2 * s * s)
        alt = self.alt_m
        dx = (nr + alt) * c * math.cos(lon) - self._x0
        dy = (nr + alt) * c * math.sin(lon) - self._y0
        dz = (nr * (1.0 - E2) + alt) * s - self._z0
        so, co, sl, cl = self._so, self._co, self._sl, self._cl
        return -so * dx + co * dy, -sl * co * dx - sl * so * dy + cl * dz

    def _lift(self, e, n):
        dx = -self._so * e - self._sl * self._co * n
        dy = self._co * e - self._sl * self._so * n
        dz = self._cl * n
        lat, lon, _ = ecef_to_geodetic(self._x0 + dx, self._y0 + dy, self._z0 + dz)
        return lat, lon

    def from_enu(self, e_m, n_m):
        """(east_m, north_m) -> WGS84 (lat_deg, lon_deg) on the ground at the frame's elevation;
        one correction step absorbs the tangent plane's lift (the round trip is sub-micrometre
        within a few kilometres)."""
        e_m = np.asarray(e_m, dtype=float)
        n_m = np.asarray(n_m, dtype=float)
        lat, lon = self._lift(e_m, n_m)
        e2, n2 = self.to_enu(lat, lon)
        return self._lift(e_m + (e_m - e2), n_m + (n_m - n2))
