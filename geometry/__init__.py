"""Where the vehicle is relative to the path it must follow: WGS84, runways, tracks.

The one definition of cross-track error (cte > 0 left of the centerline, looking along it) and
heading error (he > 0 nose left), used by the simulator, the monitor and replay alike:
``Runway`` (a straight runway, runway.py), ``Track`` (any polyline, open or closed, with rounded
corners, track.py; loaded from GeoJSON or QGC WPL files by files.py), both behind the
``Centerline`` interface (centerline.py). This room imports nothing else of ours
(tests/unit/test_dependencies.py).
"""

from geometry.centerline import Centerline, Cursor
from geometry.circuits import LAKE_CIRCUIT
from geometry.files import TrackFileError, load_track
from geometry.runway import KMWH_04, Runway
from geometry.track import GeometryError, Track
from geometry.wgs84 import wrap_angle

__all__ = [
    "KMWH_04",
    "LAKE_CIRCUIT",
    "Centerline",
    "Cursor",
    "GeometryError",
    "Runway",
    "Track",
    "TrackFileError",
    "load_track",
    "wrap_angle",
]
