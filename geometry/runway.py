"""WGS84 <-> runway frame: the one definition of cross-track and heading error.

Used by the simulator and the monitor alike. Conventions (as TinyTaxiNet, DESIGN.md):

- ``along_m``: distance along the centerline from the threshold, positive down the runway.
- ``cte_m``: signed cross-track error, positive when the aircraft is LEFT of the centerline
  looking down the runway.
- ``he_rad``: signed heading error, positive when the nose points left of the runway direction
  (counter-clockwise seen from above), i.e. ``he = runway_heading - aircraft_heading``, wrapped
  to (-pi, pi].

Positions go through ECEF and a local East-North-Up tangent plane at the threshold, so the
conversion is exact on the WGS84 ellipsoid (no flat-earth approximation beyond the tangent
plane, whose error over a 3 km runway is below a millimetre laterally). All functions accept
scalars or numpy arrays and broadcast.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from geometry.wgs84 import A_M, E2, ecef_to_geodetic, geodetic_to_ecef, wrap_angle


@functools.lru_cache(maxsize=64)
def _frame(rw: Runway) -> tuple[float, ...]:
    """Per-runway constants of the scalar paths: threshold ECEF, ENU rotation, heading."""
    x0, y0, z0 = geodetic_to_ecef(rw.threshold_lat_deg, rw.threshold_lon_deg, rw.elevation_m)
    lat0 = math.radians(rw.threshold_lat_deg)
    lon0 = math.radians(rw.threshold_lon_deg)
    return (
        float(x0),
        float(y0),
        float(z0),
        math.sin(lat0),
        math.cos(lat0),
        math.sin(lon0),
        math.cos(lon0),
        math.sin(rw.heading_rad),
        math.cos(rw.heading_rad),
    )


@dataclass(frozen=True)
class Runway:
    """A runway: threshold position, true heading and size.

    ``heading_rad`` is the true heading of the centerline (clockwise from north) looking from
    the threshold down the runway.
    """

    name: str
    threshold_lat_deg: float
    threshold_lon_deg: float
    heading_rad: float
    length_m: float
    width_m: float
    elevation_m: float = 0.0

    @classmethod
    def from_endpoints(
        cls,
        name: str,
        threshold: tuple[float, float],
        far_end: tuple[float, float],
        width_m: float,
        elevation_m: float = 0.0,
    ) -> Runway:
        """Build a runway from threshold and far-end (lat_deg, lon_deg)."""
        probe = cls(name, threshold[0], threshold[1], 0.0, 1.0, width_m, elevation_m)
        e, n = probe._enu(far_end[0], far_end[1])
        return cls(
            name,
            threshold[0],
            threshold[1],
            float(math.atan2(e, n)) % (2 * math.pi),
            float(math.hypot(e, n)),
            width_m,
            elevation_m,
        )

    # -- ENU plane at the threshold ---------------------------------------------------------
    def _enu(self, lat_deg, lon_deg):
        x, y, z = geodetic_to_ecef(lat_deg, lon_deg, self.elevation_m)
        x0, y0, z0 = geodetic_to_ecef(
            self.threshold_lat_deg, self.threshold_lon_deg, self.elevation_m
        )
        dx, dy, dz = x - x0, y - y0, z - z0
        lat0 = math.radians(self.threshold_lat_deg)
        lon0 = math.radians(self.threshold_lon_deg)
        sl, cl = math.sin(lat0), math.cos(lat0)
        so, co = math.sin(lon0), math.cos(lon0)
        e = -so * dx + co * dy
        n = -sl * co * dx - sl * so * dy + cl * dz
        return e, n

    def _from_enu(self, e, n):
        lat0 = math.radians(self.threshold_lat_deg)
        lon0 = math.radians(self.threshold_lon_deg)
        sl, cl = math.sin(lat0), math.cos(lat0)
        so, co = math.sin(lon0), math.cos(lon0)
        x0, y0, z0 = geodetic_to_ecef(
            self.threshold_lat_deg, self.threshold_lon_deg, self.elevation_m
        )
        # Points on the tangent plane (u = 0) are lifted to the runway elevation afterwards.
        dx = -so * e - sl * co * n
        dy = co * e - sl * so * n
        dz = cl * n
        lat, lon, _ = ecef_to_geodetic(x0 + dx, y0 + dy, z0 + dz)
        return lat, lon

    # -- runway frame ------------------------------------------------------------------------
    def to_runway(self, lat_deg, lon_deg):
        """WGS84 -> (along_m, cte_m). cte > 0 left of the centerline looking down the runway."""
        e, n = self._enu(lat_deg, lon_deg)
        s, c = math.sin(self.heading_rad), math.cos(self.heading_rad)
        along = s * e + c * n
        cte = -c * e + s * n
        return along, cte

    def to_runway_scalar(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """:meth:`to_runway` for one point, in plain floats: the same operations in the same
        order with ``math`` instead of numpy scalars (and the threshold's ECEF computed once),
        so the result equals ``to_runway``'s wherever numpy's scalar sin/cos/sqrt are libm's
        (tests/unit/test_core_fast_paths.py checks it); ~5x faster, for per-fix use."""
        if not (math.isfinite(lat_deg) and math.isfinite(lon_deg)):
            # math.sin raises on inf where numpy gives NaN: keep to_runway's answer.
            along, cte = self.to_runway(lat_deg, lon_deg)
            return float(along), float(cte)
        x0, y0, z0, sl, cl, so, co, sh, ch = _frame(self)
        lat = math.radians(lat_deg)
        lon = math.radians(lon_deg)
        s, c = math.sin(lat), math.cos(lat)
        n = A_M / math.sqrt(1.0 - E2 * s * s)
        alt = self.elevation_m
        dx = (n + alt) * c * math.cos(lon) - x0
        dy = (n + alt) * c * math.sin(lon) - y0
        dz = (n * (1.0 - E2) + alt) * s - z0
        e = -so * dx + co * dy
        nn = -sl * co * dx - sl * so * dy + cl * dz
        return sh * e + ch * nn, -ch * e + sh * nn

    def heading_error_scalar(self, heading_rad: float) -> float:
        """:meth:`heading_error` for one float (the same wrap, Python's float modulo follows
        the same rule as numpy's)."""
        return (self.heading_rad - heading_rad + math.pi) % (2.0 * math.pi) - math.pi

    def from_runway(self, along_m, cte_m):
        """(along_m, cte_m) -> WGS84 (lat_deg, lon_deg) on the runway surface.

        The inverse of :meth:`to_runway`, iterated once to absorb the tangent-plane lift.
        """
        along_m = np.asarray(along_m, dtype=float)
        cte_m = np.asarray(cte_m, dtype=float)
        s, c = math.sin(self.heading_rad), math.cos(self.heading_rad)
        e = s * along_m - c * cte_m
        n = c * along_m + s * cte_m
        lat, lon = self._from_enu(e, n)
        # One Newton-style correction: the geodetic lift moves the point by micrometres.
        a2, c2 = self.to_runway(lat, lon)
        de_a, de_c = along_m - a2, cte_m - c2
        lat, lon = self._from_enu(e + s * de_a - c * de_c, n + c * de_a + s * de_c)
        return lat, lon

    def heading_error(self, heading_rad, along_m=None):
        """Aircraft true heading (clockwise from north) -> he_rad, > 0 nose left. (``along_m``
        is the centerline interface's; a runway's tangent is the same everywhere.)"""
        return wrap_angle(self.heading_rad - np.asarray(heading_rad))

    def heading_from_error(self, he_rad, along_m=None):
        """Inverse of :meth:`heading_error`: he_rad -> true heading in [0, 2 pi)."""
        return (self.heading_rad - np.asarray(he_rad)) % (2.0 * math.pi)

    # -- the centerline interface a Track has too (geometry/track.py) -----------------------
    closed = False

    @property
    def reference_lat_lon(self) -> tuple[float, float]:
        """Where the tracker computes the sun: the threshold."""
        return self.threshold_lat_deg, self.threshold_lon_deg

    def cursor(self) -> RunwayCursor:
        """The per-fix projector (a runway needs no memory of earlier fixes)."""
        return RunwayCursor(self)

    def to_path(self, lat_deg, lon_deg):
        """:meth:`to_runway`."""
        return self.to_runway(lat_deg, lon_deg)

    def from_path(self, along_m, cte_m):
        """:meth:`from_runway`."""
        return self.from_runway(along_m, cte_m)

    def heading_at(self, along_m):
        """Tangent heading at ``along_m``: the runway's, everywhere."""
        return np.full(np.shape(along_m), self.heading_rad)

    def curvature_at(self, along_m):
        """0: a runway is straight."""
        return np.zeros(np.shape(along_m))


class RunwayCursor:
    """:class:`geometry.track.TrackCursor`'s interface for a runway: ``project`` is
    :meth:`Runway.to_runway_scalar`, the tangent is constant and the curvature 0."""

    __slots__ = ("track", "heading_rad", "sin_h", "cos_h", "curvature_1pm", "progress_m")

    def __init__(self, runway: Runway) -> None:
        self.track = runway
        self.heading_rad = runway.heading_rad
        self.sin_h = math.sin(runway.heading_rad)
        self.cos_h = math.cos(runway.heading_rad)
        self.curvature_1pm = 0.0
        self.progress_m = math.nan

    def reset(self) -> None:
        self.progress_m = math.nan

    def project(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        along, cte = self.track.to_runway_scalar(lat_deg, lon_deg)
        self.progress_m = along
        return along, cte

    def heading_error(self, heading_rad: float) -> float:
        return self.track.heading_error_scalar(heading_rad)


# The study's runway: Grant County International (KMWH), runway 04.
KMWH_04 = Runway(
    name="KMWH 04",
    threshold_lat_deg=47.196890,
    threshold_lon_deg=-119.332600,
    heading_rad=math.radians(53.7),
    length_m=2982.0,
    width_m=20.0,
    elevation_m=360.0,
)
