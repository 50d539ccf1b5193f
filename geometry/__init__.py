"""Where the vehicle is relative to the path it must follow: WGS84, runways, tracks.

The one definition of cross-track error (cte > 0 left of the centerline, looking along it) and
heading error (he > 0 nose left), used by the simulator, the monitor and replay alike. This
room imports nothing else of ours (tests/unit/test_dependencies.py).
"""

from geometry.runway import KMWH_04, Runway
from geometry.wgs84 import wrap_angle

__all__ = ["KMWH_04", "Runway", "wrap_angle"]
