"""Typed MAVLink messages that travel between rooms, in WIRE units (ints as on the wire).

The monitor's inputs are the SI samples of samples.py; these are the other messages: what the
companion sends (HEARTBEAT, STATUSTEXT, COMMAND_LONG, REQUEST_DATA_STREAM), what it receives
back (COMMAND_ACK), what the autopilot emulator sends and parses, and what a ground station or
the SITL driver (sim/sitl_driver.py) sends and reads (RC_CHANNELS_OVERRIDE, PARAM_SET,
PARAM_VALUE, SITL's SIMSTATE). No pymavlink here:
mavlink_io/wire.py converts to and from bytes. Field names follow the MAVLink XML.
"""

from __future__ import annotations

from dataclasses import dataclass

STATUSTEXT_LEN = 50  # bytes in STATUSTEXT.text


@dataclass(frozen=True, slots=True)
class Heartbeat:
    mav_type: int
    autopilot: int
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0


@dataclass(frozen=True, slots=True)
class StatusText:
    """One STATUSTEXT packet: ``text`` at most 50 bytes; ``id`` 0 = not chunked."""

    severity: int
    text: bytes
    id: int = 0
    chunk_seq: int = 0


@dataclass(frozen=True, slots=True)
class CommandLong:
    target_system: int
    target_component: int
    command: int
    confirmation: int = 0
    params: tuple[float, float, float, float, float, float, float] = (0.0,) * 7


@dataclass(frozen=True, slots=True)
class CommandAck:
    command: int
    result: int
    target_system: int = 0
    target_component: int = 0
    progress: int = 0


@dataclass(frozen=True, slots=True)
class RequestDataStream:
    target_system: int
    target_component: int
    stream_id: int
    rate_hz: int
    start: int = 1


@dataclass(frozen=True, slots=True)
class NamedValueFloat:
    time_boot_ms: int
    name: str
    value: float


@dataclass(frozen=True, slots=True)
class DebugVect:
    name: str
    time_usec: int
    x: float
    y: float
    z: float = 0.0


@dataclass(frozen=True, slots=True)
class GlobalPositionInt:
    """lat/lon degE7, alt/relative_alt mm, vx/vy/vz cm/s, hdg cdeg (65535 unknown)."""

    time_boot_ms: int
    lat: int
    lon: int
    alt: int
    relative_alt: int
    vx: int
    vy: int
    vz: int
    hdg: int


@dataclass(frozen=True, slots=True)
class AttitudeMsg:
    """Angles rad, rates rad/s."""

    time_boot_ms: int
    roll: float
    pitch: float
    yaw: float
    rollspeed: float = 0.0
    pitchspeed: float = 0.0
    yawspeed: float = 0.0


@dataclass(frozen=True, slots=True)
class VfrHud:
    """Speeds m/s, heading integer degrees 0..359, throttle percent, alt m, climb m/s."""

    airspeed: float
    groundspeed: float
    heading: int
    throttle: int
    alt: float
    climb: float = 0.0


@dataclass(frozen=True, slots=True)
class GpsRawInt:
    """lat/lon degE7, alt mm, eph/epv HDOP x100, vel cm/s, cog cdeg, h_acc mm."""

    time_usec: int
    fix_type: int
    lat: int
    lon: int
    alt: int
    eph: int
    epv: int
    vel: int
    cog: int
    satellites_visible: int
    h_acc: int = 0


@dataclass(frozen=True, slots=True)
class SystemTimeMsg:
    time_unix_usec: int
    time_boot_ms: int


@dataclass(frozen=True, slots=True)
class EkfStatusReport:
    flags: int
    velocity_variance: float
    pos_horiz_variance: float
    pos_vert_variance: float
    compass_variance: float
    terrain_alt_variance: float


@dataclass(frozen=True, slots=True)
class RcChannelsOverride:
    """PWM in us per channel 1..8; 65535 leaves a channel alone, 0 releases it to the radio.
    ArduPilot obeys it only from its ground station's system id (SYSID_MYGCS, 255)."""

    target_system: int
    target_component: int
    channels: tuple[int, int, int, int, int, int, int, int] = (65535,) * 8


@dataclass(frozen=True, slots=True)
class ParamSet:
    """Set one parameter (``name`` at most 16 bytes); ``param_type`` MAV_PARAM_TYPE (9 REAL32)."""

    target_system: int
    target_component: int
    name: str
    value: float
    param_type: int = 9


@dataclass(frozen=True, slots=True)
class ParamValue:
    name: str
    value: float
    param_type: int
    param_count: int
    param_index: int


@dataclass(frozen=True, slots=True)
class SimState:
    """ArduPilot SITL's TRUE simulated state (not the EKF's): angles rad, lat/lng degE7."""

    roll: float
    pitch: float
    yaw: float
    lat: int
    lng: int


OutMessage = (
    Heartbeat
    | StatusText
    | CommandLong
    | CommandAck
    | RequestDataStream
    | NamedValueFloat
    | DebugVect
    | GlobalPositionInt
    | AttitudeMsg
    | VfrHud
    | GpsRawInt
    | SystemTimeMsg
    | EkfStatusReport
    | RcChannelsOverride
    | ParamSet
)
