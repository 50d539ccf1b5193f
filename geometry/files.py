"""Track files: a GeoJSON LineString, or a QGC / Mission Planner waypoint file (QGC WPL 110).

GeoJSON (RFC 7946): a ``LineString`` geometry, a ``Feature`` holding one, or a
``FeatureCollection`` with exactly one LineString feature. Coordinates are
``[lon, lat(, alt)]``. The feature's ``properties`` may give ``name``, ``width_m``,
``turn_radius_m``, ``closed`` and ``elevation_m``; a line whose last point repeats its first is
closed.

QGC WPL 110 (the text format QGroundControl and Mission Planner save as ``.waypoints``): a
``QGC WPL 110`` header, then one tab-separated item per line: ``seq current frame command p1
p2 p3 p4 lat lon alt autocontinue``. Item 0 is the home position (ArduPilot's convention) and
is not part of the route; NAV_WAYPOINT (16) and NAV_SPLINE_WAYPOINT (82) items are the
waypoints; a DO_JUMP (177) back to the first waypoint, or a last waypoint equal to the first,
makes the route a closed circuit. Width and turn radius are not in the file: the caller gives
them.

Arguments the caller passes override the file's properties. Errors name the file and what was
expected (:class:`TrackFileError`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from geometry.track import GeometryError, Track

NAV_WAYPOINT = 16
NAV_SPLINE_WAYPOINT = 82
DO_JUMP = 177
_WAYPOINT_COMMANDS = (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT)


class TrackFileError(GeometryError):
    """A track file is missing, malformed, or describes no usable path."""


def load_track(
    path: str | Path,
    width_m: float | None = None,
    turn_radius_m: float | None = None,
    closed: bool | None = None,
    name: str | None = None,
    elevation_m: float | None = None,
) -> Track:
    """A :class:`Track` from a ``.geojson``/``.json`` or ``.waypoints``/``.txt`` (WPL) file."""
    path = Path(path)
    if not path.is_file():
        raise TrackFileError(f"track file not found: {path}")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise TrackFileError(f"{path}: not readable as text ({exc})") from None
    if text.lstrip().startswith("QGC WPL"):
        props, points, loop = _parse_wpl(text, path)
    else:
        props, points, loop = _parse_geojson(text, path)
    given = {
        "name": name,
        "width_m": width_m,
        "turn_radius_m": turn_radius_m,
        "closed": closed,
        "elevation_m": elevation_m,
    }
    for k, v in given.items():
        if v is not None:
            props[k] = v
    if "width_m" not in props:
        raise TrackFileError(f"{path}: no width_m (give it in the file's properties or the config)")
    lat_lon = [(p[0], p[1]) for p in points]
    is_closed = bool(props.get("closed", loop or (len(lat_lon) > 2 and lat_lon[0] == lat_lon[-1])))
    if is_closed and len(lat_lon) > 1 and lat_lon[0] == lat_lon[-1]:
        lat_lon = lat_lon[:-1]
    elev = props.get("elevation_m")
    if elev is None:
        alts = [p[2] for p in points if len(p) > 2 and math.isfinite(p[2])]
        elev = sum(alts) / len(alts) if alts else 0.0
    try:
        return Track(
            str(props.get("name", path.stem)),
            lat_lon,
            width_m=_number(props["width_m"], "width_m", path),
            closed=is_closed,
            turn_radius_m=_number(props.get("turn_radius_m", 0.0), "turn_radius_m", path),
            elevation_m=_number(elev, "elevation_m", path),
        )
    except TrackFileError:
        raise
    except GeometryError as exc:
        raise TrackFileError(f"{path}: {exc}") from None


def _number(v, key: str, path: Path) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise TrackFileError(f"{path}: {key} {v!r}: expected a finite number")
    return float(v)


def _check_lat_lon(lat: float, lon: float, where: str, path: Path) -> None:
    if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
        raise TrackFileError(f"{path}: {where}: ({lat}, {lon}) is not a WGS84 latitude/longitude")


def _parse_geojson(text: str, path: Path):
    try:
        doc = json.loads(text)
    except ValueError as exc:
        raise TrackFileError(f"{path}: neither GeoJSON nor a QGC WPL file ({exc})") from None
    props: dict = {}
    geom = doc
    if isinstance(doc, dict) and doc.get("type") == "FeatureCollection":
        lines = [
            f
            for f in doc.get("features") or []
            if isinstance(f, dict) and (f.get("geometry") or {}).get("type") == "LineString"
        ]
        if len(lines) != 1:
            raise TrackFileError(
                f"{path}: expected exactly one LineString feature, found {len(lines)}"
            )
        doc = lines[0]
    if isinstance(doc, dict) and doc.get("type") == "Feature":
        props = dict(doc.get("properties") or {})
        geom = doc.get("geometry")
    if not (isinstance(geom, dict) and geom.get("type") == "LineString"):
        found = geom.get("type") if isinstance(geom, dict) else type(geom).__name__
        raise TrackFileError(f"{path}: expected a GeoJSON LineString, found {found!r}")
    coords = geom.get("coordinates")
    if not isinstance(coords, list) or len(coords) < 2:
        raise TrackFileError(f"{path}: a LineString needs at least 2 coordinates")
    points = []
    for i, c in enumerate(coords):
        if (
            not isinstance(c, list)
            or len(c) < 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in c)
        ):
            raise TrackFileError(f"{path}: coordinate {i}: expected [lon, lat(, alt)], found {c!r}")
        lon, lat = float(c[0]), float(c[1])
        _check_lat_lon(lat, lon, f"coordinate {i}", path)
        points.append((lat, lon, float(c[2])) if len(c) > 2 else (lat, lon))
    return props, points, False


def _parse_wpl(text: str, path: Path):
    lines = text.splitlines()
    header = lines[0].split()
    if header[:3] != ["QGC", "WPL", "110"]:
        raise TrackFileError(f"{path}: expected header 'QGC WPL 110', found {lines[0].strip()!r}")
    points = []
    first_seq = None
    loop = False
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        f = line.split("\t") if "\t" in line else line.split()
        if len(f) != 12:
            raise TrackFileError(f"{path}:{lineno}: expected 12 fields, found {len(f)}")
        try:
            seq, cmd = int(f[0]), int(f[3])
            p1 = float(f[4])
            lat, lon, alt = float(f[8]), float(f[9]), float(f[10])
        except ValueError:
            raise TrackFileError(
                f"{path}:{lineno}: not a waypoint line: {line.strip()!r}"
            ) from None
        if seq == 0:
            continue  # home
        if cmd in _WAYPOINT_COMMANDS:
            _check_lat_lon(lat, lon, f"line {lineno}", path)
            if first_seq is None:
                first_seq = seq
            points.append((lat, lon, alt))
        elif cmd == DO_JUMP and first_seq is not None and int(p1) == first_seq:
            loop = True
    if len(points) < 2:
        raise TrackFileError(f"{path}: expected at least 2 waypoints, found {len(points)}")
    # WPL altitudes are relative to home in the usual frame 3: not an elevation.
    points = [(p[0], p[1]) for p in points]
    return {}, points, loop
