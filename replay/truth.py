"""Ground truth from the log itself: the actual cte and he of every recorded position.

The log's GLOBAL_POSITION_INT positions go through ``geometry`` (the one definition
of signs) to the runway frame; the heading is the latest ATTITUDE yaw at or before the fix
(float radians on the wire), else the fix's own ``hdg`` (centidegrees), else VFR_HUD heading
(whole degrees). Fixes with no heading from any of them are dropped.

Units: ``t_ns`` int ns (log time), ``cte_m`` metres (> 0 left), ``he_deg`` DEGREES (> 0 nose
left, the unit of the he requirement and its models); ``y`` in the requirement's units.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from geometry import Centerline
from mavlink_io.samples import Attitude, HudSample, PositionFix, Sample


@dataclass(frozen=True)
class Truth:
    """Per-fix actual state, arrays of shape (N,), time-ordered."""

    t_ns: np.ndarray  # int64
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    along_m: np.ndarray
    cte_m: np.ndarray
    he_deg: np.ndarray
    heading_deg: np.ndarray
    speed_mps: np.ndarray

    def __len__(self) -> int:
        return len(self.t_ns)

    def y(self, requirement: str, threshold: float) -> np.ndarray:
        """Safety metric |x| - threshold for ``requirement`` 'cte' (m) or 'he' (deg)."""
        x = self.cte_m if requirement == "cte" else self.he_deg
        return np.abs(x) - threshold


class TruthBuilder:
    """Collects the samples truth needs while a replay streams past (O(1) per sample)."""

    def __init__(self) -> None:
        self._rows: list[tuple[int, float, float, float, float, float, float]] = []
        self._yaw: float | None = None
        self._hud: float | None = None

    def add(self, s: Sample) -> None:
        if isinstance(s, PositionFix):
            hdg = self._yaw
            if hdg is None:
                hdg = s.heading_rad if s.heading_rad is not None else self._hud
            if hdg is None:
                return
            speed = math.hypot(s.vn_mps, s.ve_mps)
            self._rows.append((s.t_ns, s.lat_deg, s.lon_deg, s.alt_m, hdg, speed, 0.0))
        elif isinstance(s, Attitude):
            self._yaw = s.yaw_rad
        elif isinstance(s, HudSample):
            self._hud = s.heading_rad

    def extend(self, samples: Iterable[Sample]) -> TruthBuilder:
        for s in samples:
            self.add(s)
        return self

    def build(self, runway: Centerline) -> Truth:
        if not self._rows:
            z = np.zeros(0)
            return Truth(np.zeros(0, np.int64), z, z, z, z, z, z, z, z)
        a = np.array([r[1:6] for r in self._rows], dtype=float)
        t = np.array([r[0] for r in self._rows], dtype=np.int64)
        lat, lon, alt, hdg, speed = a.T
        along, cte = runway.to_path(lat, lon)  # the fixes of one vehicle, in time order
        he = np.degrees(runway.heading_error(hdg, along))
        return Truth(
            t_ns=t,
            lat_deg=lat,
            lon_deg=lon,
            alt_m=alt,
            along_m=np.asarray(along, float),
            cte_m=np.asarray(cte, float),
            he_deg=np.asarray(he, float),
            heading_deg=np.degrees(np.mod(hdg, 2 * math.pi)),
            speed_mps=speed,
        )
