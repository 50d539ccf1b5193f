"""The config's ``track:`` section (instead of ``runway:``): a centerline of any shape.

track: circuit.geojson                     # a file (GeoJSON LineString or QGC WPL 110)
track:                                     # a file with overrides
  file: route.waypoints
  width_m: 23                              # required for WPL files (not in the format)
  turn_radius_m: 30                        # fillet radius of the corners (0: sharp)
  closed: false                            # default: from the file
  elevation_m: 360
  name: apron to 04
track:                                     # inline (this is how the effective config is
  name: circuit                            # written, so a run's config is self-contained)
  waypoints: [[47.1, -119.3], [47.2, -119.3], ...]   # [lat_deg, lon_deg]
  width_m: 13
  closed: true
  turn_radius_m: 12
  elevation_m: 0
  reacquire_m: 26                          # optional: default 2 x width (geometry/track.py)
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from companion.errors import ConfigError
from geometry import GeometryError, Track, load_track

_FILE_KEYS = {"file", "width_m", "turn_radius_m", "closed", "elevation_m", "name"}
_INLINE_KEYS = {
    "name",
    "waypoints",
    "width_m",
    "closed",
    "turn_radius_m",
    "elevation_m",
    "reacquire_m",
}


def _number(d: dict, key: str, where: str, default=None, lo: float | None = None):
    v = d.get(key, default)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(f"{where}.{key}: expected a number, found {v!r}")
    if lo is not None and v < lo:
        raise ConfigError(f"{where}.{key}: expected >= {lo}, found {v!r}")
    return float(v)


def _bool(d: dict, key: str, where: str, default=None):
    v = d.get(key, default)
    if v is not None and not isinstance(v, bool):
        raise ConfigError(f"{where}.{key}: expected true or false, found {v!r}")
    return v


def parse_track(data: Any, key: str, base: Path) -> Track:
    """A :class:`geometry.Track` from the ``track`` value (module docstring)."""
    if isinstance(data, str):
        data = {"file": data}
    if not isinstance(data, dict):
        raise ConfigError(f"{key}: expected a file name or a mapping, found {data!r}")
    if "file" in data:
        extra = sorted(set(data) - _FILE_KEYS)
        if extra:
            raise ConfigError(f"{key}: unknown key(s) {extra} beside 'file'")
        path = Path(str(data["file"]))
        path = path if path.is_absolute() else base / path
        try:
            return load_track(
                path,
                width_m=_number(data, "width_m", key, lo=0.0),
                turn_radius_m=_number(data, "turn_radius_m", key, lo=0.0),
                closed=_bool(data, "closed", key),
                name=str(data["name"]) if "name" in data else None,
                elevation_m=_number(data, "elevation_m", key),
            )
        except GeometryError as exc:
            raise ConfigError(f"{key}.file: {exc}") from None
    extra = sorted(set(data) - _INLINE_KEYS)
    if extra:
        raise ConfigError(f"{key}: unknown key(s) {extra} (expected 'file' or 'waypoints')")
    wps = data.get("waypoints")
    if not isinstance(wps, list) or not all(
        isinstance(p, list | tuple) and len(p) == 2 and all(isinstance(v, int | float) for v in p)
        for p in wps
    ):
        raise ConfigError(f"{key}.waypoints: expected a list of [lat_deg, lon_deg], found {wps!r}")
    if "width_m" not in data:
        raise ConfigError(f"{key}: width_m is required")
    try:
        return Track(
            str(data.get("name", "track")),
            [(float(a), float(b)) for a, b in wps],
            width_m=_number(data, "width_m", key, lo=0.0),
            closed=bool(_bool(data, "closed", key, False)),
            turn_radius_m=_number(data, "turn_radius_m", key, 0.0, lo=0.0),
            elevation_m=_number(data, "elevation_m", key, 0.0),
            reacquire_m=_number(data, "reacquire_m", key, lo=0.0),
        )
    except GeometryError as exc:
        raise ConfigError(f"{key}: {exc}") from None


def dump_track(tr: Track) -> dict[str, Any]:
    """The inline form of ``tr`` (``parse_track(dump_track(t)) == t``)."""
    return {
        "name": tr.name,
        "waypoints": [[lat, lon] for lat, lon in tr.waypoints],
        "width_m": tr.width_m,
        "closed": tr.closed,
        "turn_radius_m": tr.turn_radius_m,
        "elevation_m": tr.elevation_m,
        "reacquire_m": tr.reacquire_m,
    }
