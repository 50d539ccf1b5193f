"""Typed samples decoded from MAVLink, the only thing the monitor core consumes.

Pure data: no pymavlink import here, so the core can use these without touching bytes.
Time ``t_ns`` is integer nanoseconds on the driver's clock (monotonic live, log time in replay).
SI units inside; degrees only where the name says ``_deg`` (geodetic coordinates).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class PositionFix:
    """GLOBAL_POSITION_INT. ``heading_rad`` is None when the autopilot reports 65535."""

    t_ns: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    vn_mps: float
    ve_mps: float
    heading_rad: float | None
    time_boot_ms: int


@dataclass(frozen=True, slots=True)
class Attitude:
    """ATTITUDE: yaw in radians (true heading, clockwise from north, wrapped as sent)."""

    t_ns: int
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    yawspeed_radps: float
    time_boot_ms: int


@dataclass(frozen=True, slots=True)
class HudSample:
    """VFR_HUD: heading (converted to rad) and ground speed."""

    t_ns: int
    heading_rad: float
    groundspeed_mps: float


@dataclass(frozen=True, slots=True)
class GpsStatus:
    """GPS_RAW_INT quality fields. ``h_acc_m`` is None when not reported."""

    t_ns: int
    fix_type: int
    satellites: int
    eph_m: float | None
    h_acc_m: float | None


@dataclass(frozen=True, slots=True)
class SystemTime:
    """SYSTEM_TIME: the autopilot's UTC clock."""

    t_ns: int
    time_unix_usec: int


@dataclass(frozen=True, slots=True)
class EkfStatus:
    """EKF_STATUS_REPORT flags and variances."""

    t_ns: int
    flags: int
    pos_horiz_variance: float


@dataclass(frozen=True, slots=True)
class VehicleState:
    """HEARTBEAT of the autopilot: mode and armed state."""

    t_ns: int
    system_id: int
    component_id: int
    vehicle_type: int
    autopilot: int
    custom_mode: int
    armed: bool


@dataclass(frozen=True, slots=True)
class EstimatorOutput:
    """The learned component's outputs at one frame: cte (m, > 0 left) and he (rad, > 0 nose left)
    for a TinyTaxiNet-like estimator, or ``steer_rad`` (> 0 left) for a steering-angle estimator
    (a Dave-2-like lane keeper; its cte and he are then NaN).

    A value may be NaN when the estimator published garbage; the core counts and drops it.
    """

    t_ns: int
    cte_m: float
    he_rad: float
    steer_rad: float = float("nan")


Sample = (
    PositionFix
    | Attitude
    | HudSample
    | GpsStatus
    | SystemTime
    | EkfStatus
    | VehicleState
    | EstimatorOutput
)
