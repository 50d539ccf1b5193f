"""Built-in tracks (as ``KMWH_04`` is the built-in runway).

``LAKE_CIRCUIT``: the ADS case study's closed circuit, 1.1 km counter-clockwise: a 220 m
straight, 25 m-radius bends and a U-shaped dip; 13 m wide (|cte| = 5 m leaves the car less
than 0.5 m of clearance to the edge, as in the study). ``configs/tracks/lake_circuit.geojson``
is the same track as a file (tests/unit/test_geometry_track.py checks they agree).
"""

from geometry.track import Track

LAKE_CIRCUIT_WAYPOINTS: tuple[tuple[float, float], ...] = (
    (47.215, -119.295),
    (47.21499996, -119.29209587),
    (47.21526976, -119.29103981),
    (47.21589935, -119.29064374),
    (47.21652897, -119.29103971),
    (47.21666392, -119.29196377),
    (47.21634913, -119.29249183),
    (47.21580947, -119.29275587),
    (47.21571953, -119.29315189),
    (47.21598937, -119.29354791),
    (47.21652903, -119.2936799),
    (47.21679887, -119.29420794),
    (47.21670893, -119.29526402),
    (47.21616926, -119.29579205),
    (47.21544972, -119.29566003),
)

LAKE_CIRCUIT = Track(
    "lake circuit",
    LAKE_CIRCUIT_WAYPOINTS,
    width_m=13.0,
    closed=True,
    turn_radius_m=25.0,
    elevation_m=330.0,
)
