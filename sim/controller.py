"""The study's proportional taxi controller and bang-bang throttle (vectorised over vehicles).

Steering law (NASA ULI X-Plane simulator, used by the ACT study):

    steering_deg = -0.74 * cte_m - 0.44 * he_deg

Sign check. In the study's Dubins model the state evolves as ``cte' = v sin(he)`` and
``he' = (v / L) tan(steering)``: a positive heading error moves the aircraft towards positive
cte, and a positive steering angle turns it towards positive he. Our convention (cte > 0 left of
the centerline, he > 0 nose left, geometry/runway.py, the same as TinyTaxiNet's) has exactly
the same structure provided the steering angle is measured positive to the LEFT
(counter-clockwise): nose left moves the aircraft left (cte grows), steering left turns the nose
left (he grows). With that sign the law is used verbatim. Linearised at v = 5 m/s, L = 5 m:

    cte'' + 0.44 cte' + 0.0646 cte = 0      (he in rad, steering in rad)

i.e. natural frequency 0.254 rad/s and damping ratio 0.87: stable and well damped, with
positive feedback gains meaning "left of the line -> steer right". (X-Plane's rudder axis is
positive to the right, which is why the study's X-Plane controller has the opposite-signed
``+0.015 cte + 0.008 he`` rudder gains; the Dubins law above is the one we reproduce.)

Throttle (same source): three-level bang-bang on ground speed, evaluated at the control tick:
idle above 5 m/s, a small setting between 3 and 5 m/s, a larger one below 3 m/s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ControllerParams:
    """Gains and actuator limits. Steering angles positive to the left (see module doc)."""

    k_cte_deg_per_m: float = 0.74
    k_he_deg_per_deg: float = 0.44
    max_steer_deg: float = 20.0
    max_steer_rate_deg_s: float = 15.0
    speed_high_mps: float = 5.0
    speed_low_mps: float = 3.0
    # Longitudinal acceleration (m/s^2) for the three throttle levels: idle, low, high.
    accel_idle_mps2: float = -0.20
    accel_low_mps2: float = 0.15
    accel_high_mps2: float = 0.50


def steering_command_rad(
    params: ControllerParams, cte_m: np.ndarray, he_rad: np.ndarray
) -> np.ndarray:
    """Commanded steering angle (rad, > 0 left) from cte (m) and he (rad), clipped to limits."""
    deg = -params.k_cte_deg_per_m * np.asarray(cte_m) - params.k_he_deg_per_deg * np.degrees(he_rad)
    lim = params.max_steer_deg
    return np.radians(np.clip(deg, -lim, lim))


def throttle_accel_mps2(params: ControllerParams, speed_mps: np.ndarray) -> np.ndarray:
    """Longitudinal acceleration the bang-bang throttle commands at this speed (m/s^2)."""
    speed_mps = np.asarray(speed_mps)
    return np.where(
        speed_mps > params.speed_high_mps,
        params.accel_idle_mps2,
        np.where(speed_mps < params.speed_low_mps, params.accel_high_mps2, params.accel_low_mps2),
    )


def rate_limited(
    current: np.ndarray, target: np.ndarray, max_rate: float, dt_s: float
) -> np.ndarray:
    """Move ``current`` towards ``target`` by at most ``max_rate * dt_s``."""
    step = max_rate * dt_s
    return current + np.clip(target - current, -step, step)
