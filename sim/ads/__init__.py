"""The lane-keeping ADS world (the study's second case study): a car on a closed circuit whose
learned component estimates the steering angle from the camera image, degraded by weather.

- ``scenarios.py``: the study's 31-run design and an LHS design for training;
- ``steering.py``: the steering-estimator error model (weather x intensity, failure modes);
- ``world.py``: ``AdsWorld``, N cars on one :class:`geometry.Track`, stepped together;
- ``generate.py``: runs of one lap, reset at the next waypoint after leaving the track, and the
  study's preprocessing into episodes (split at resets, drop < 15 s, chunk longer ones).

Model and tuning: docs/SIMULATOR.md ("The ADS world").
"""
