"""What the emulated autopilot says about the world: TaxiWorld state -> typed MAVLink messages.

Pure (no sockets, no clock): the emulator loop decides when, this module decides what.
Vehicle 0 of the world is the emulated aircraft. Time: ``time_boot_ms`` follows simulated time
(the autopilot booted ``BOOT_OFFSET_S`` before the taxi run starts); UTC is a fixed date at a
local time matching the scenario's period of day, so the monitor's episode tracker derives the
same period the world was simulated with.
"""

from __future__ import annotations

import calendar
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from companion.scenario import PeriodOfDay
from mavlink_io import messages as m
from mavlink_io.decode import EstimatorMapping, EstimatorTransport
from mavlink_io.streams import (
    MSG_ATTITUDE,
    MSG_EKF_STATUS_REPORT,
    MSG_GLOBAL_POSITION_INT,
    MSG_GPS_RAW_INT,
    MSG_SYSTEM_TIME,
    MSG_VFR_HUD,
)

BOOT_OFFSET_S = 30.0

# Rates (Hz) the emulator streams before anybody asks (ArduPilot: 1 Hz on serial1 until asked,
# docs/SITL.md; kept higher here: the harness and tests read the link without asking), also what
# a stream is set to at interval 0 and what the in-process closed loop streams.
DEFAULT_RATES_HZ: Mapping[int, float] = {
    MSG_GLOBAL_POSITION_INT: 10.0,
    MSG_ATTITUDE: 10.0,
    MSG_VFR_HUD: 4.0,
    MSG_GPS_RAW_INT: 5.0,
    MSG_SYSTEM_TIME: 4.0,
    MSG_EKF_STATUS_REPORT: 2.0,
}

# MAV_DATA_STREAM id -> the messages it turns on (ArduPilot's grouping).
DATA_STREAMS: Mapping[int, tuple[int, ...]] = {
    2: (MSG_GPS_RAW_INT,),  # EXTENDED_STATUS
    6: (MSG_GLOBAL_POSITION_INT,),  # POSITION
    10: (MSG_ATTITUDE,),  # EXTRA1
    11: (MSG_VFR_HUD,),  # EXTRA2
    12: (MSG_SYSTEM_TIME, MSG_EKF_STATUS_REPORT),  # EXTRA3
}
DATA_STREAMS_ALL = 0

# KMWH is UTC-7 in June: local 09:00, 15:00 and 23:30 on 2025-06-15.
_UTC_START = {
    PeriodOfDay.MORNING: (2025, 6, 15, 16, 0),
    PeriodOfDay.AFTERNOON: (2025, 6, 15, 22, 0),
    PeriodOfDay.NIGHT: (2025, 6, 16, 6, 30),
}

EKF_HEALTHY = 1 | 2 | 4 | 8 | 16 | 32 | 256 | 512  # attitude, velocities, positions, predicted
EKF_NO_GPS = 1 | 2 | 4 | 8 | 32 | 128  # no absolute horizontal position, constant-position mode


def utc_start_us(period: PeriodOfDay) -> int:
    """Unix time (us) at the start of the taxi run for a period of day."""
    y, mo, d, h, mi = _UTC_START[PeriodOfDay(period)]
    return calendar.timegm((y, mo, d, h, mi, 0)) * 1_000_000


@dataclass(frozen=True)
class YawError:
    """The autopilot's heading error (its EKF yaw minus the true yaw), deg: ``mean_deg`` plus an
    Ornstein-Uhlenbeck wander (``sd_deg``, ``tau_s``). It reaches ATTITUDE yaw, the
    GLOBAL_POSITION_INT hdg and VFR_HUD heading, not the velocity (the track is true)."""

    mean_deg: float = 0.0
    sd_deg: float = 0.0
    tau_s: float = 150.0


# Measured in ArduPilot SITL (bench/sitl_calibrate.py heading; docs/SITL.md): ArduRover's EKF3
# yaw read +2.2 deg from the true yaw a minute after boot, ~+1 deg after three, -0.9 deg after
# eight (RMS 1.1 deg over 8 min); ArduPlane's +0.37..+0.55 deg. Its GPS course: within 0.3 deg.
MEASURED_YAW_ERROR = {
    "ardupilot-rover": YawError(0.0, 1.1, 150.0),
    "ardupilot-plane": YawError(0.47, 0.07, 150.0),
}


class TelemetryBuilder:
    """Builds the messages of vehicle 0 of ``world`` (a sim.world.TaxiWorld, or the ADS's
    sim.ads.world.AdsWorld with a steering-estimator ``mapping``). ``yaw_error``
    (None: none), the autopilot's own yaw error, is drawn from ``yaw_seed`` alone, apart from
    the world's noise streams, and comes on top of ``yaw_offset_rad``."""

    def __init__(
        self,
        world,
        mapping: EstimatorMapping | None = None,
        yaw_error: YawError | None = None,
        yaw_seed: int = 0,
    ) -> None:
        self.world = world
        self.mapping = mapping or EstimatorMapping()
        self.utc0_us = utc_start_us(world.scenarios[0].period)
        self._prev_he = float(world.he_rad[0])
        self._prev_t = world.t_s
        self.yaw_rate = 0.0
        self.boot_t_s = -BOOT_OFFSET_S  # simulated time at which the autopilot booted
        self._pos_cache: tuple[float, float, float, float, float] | None = None
        self._pos_t = math.nan  # world time of the cached position
        # Reported yaw minus the true track (rad, clockwise): a misaligned compass/EKF yaw or a
        # crab; position and velocity stay on the true track (a shifted test world).
        self.yaw_offset_rad = 0.0
        self._yaw = yaw_error
        self.yaw_error_rad = 0.0
        if yaw_error is not None:
            self._yaw_rng = np.random.default_rng([yaw_seed, 0x7A11])
            self._yaw_ou = float(self._yaw_rng.standard_normal())  # stationary start
            self.yaw_error_rad = math.radians(yaw_error.mean_deg + yaw_error.sd_deg * self._yaw_ou)

    def after_step(self) -> None:
        """Update derived rates (and the yaw error) once per world step."""
        w = self.world
        dt = w.t_s - self._prev_t
        if dt > 0:
            dhe = math.remainder(float(w.he_rad[0]) - self._prev_he, 2 * math.pi)
            self.yaw_rate = -dhe / dt  # clockwise positive, like the heading
            y = self._yaw
            if y is not None:
                a = math.exp(-dt / y.tau_s)
                z = float(self._yaw_rng.standard_normal())
                self._yaw_ou = a * self._yaw_ou + math.sqrt(1.0 - a * a) * z
                self.yaw_error_rad = math.radians(y.mean_deg + y.sd_deg * self._yaw_ou)
        self._prev_he, self._prev_t = float(w.he_rad[0]), w.t_s

    def boot_ms(self) -> int:
        return int(round((self.world.t_s - self.boot_t_s) * 1000))

    def unix_us(self) -> int:
        return self.utc0_us + int(round(self.world.t_s * 1e6))

    def _pos(self) -> tuple[float, float, float, float, float]:
        # Once per world step, not once per message: the geodesy dominates the emulator's cost.
        if self._pos_t != self.world.t_s or self._pos_cache is None:
            self._pos_cache, self._pos_t = self._compute_pos(), self.world.t_s
        return self._pos_cache

    def _compute_pos(self) -> tuple[float, float, float, float, float]:
        w = self.world
        lat, lon = w.lat_lon()
        hdg = float(w.heading_rad[0])
        v = float(w.speed_mps[0])
        return float(lat[0]), float(lon[0]), hdg, v * math.cos(hdg), v * math.sin(hdg)

    def message(self, msg_id: int, gps_ok: bool = True) -> m.OutMessage:
        """The current value of one telemetry message."""
        w = self.world
        lat, lon, hdg, vn, ve = self._pos()
        alt_mm = int(round(w.runway.elevation_m * 1000))
        hdg_cdeg = int(round(math.degrees(hdg) * 100)) % 36000  # the track (GPS course)
        yaw = hdg + self.yaw_offset_rad + self.yaw_error_rad  # what the yaw fields report
        yaw_cdeg = int(round(math.degrees(yaw) * 100)) % 36000
        if msg_id == MSG_GLOBAL_POSITION_INT:
            if not gps_ok:  # ArduPilot without a position estimate
                return m.GlobalPositionInt(self.boot_ms(), 0, 0, 0, 0, 0, 0, 0, yaw_cdeg)
            return m.GlobalPositionInt(
                self.boot_ms(),
                int(round(lat * 1e7)),
                int(round(lon * 1e7)),
                alt_mm,
                0,
                int(round(vn * 100)),
                int(round(ve * 100)),
                0,
                yaw_cdeg,
            )
        if msg_id == MSG_ATTITUDE:
            yaw = math.remainder(yaw, 2 * math.pi)
            return m.AttitudeMsg(self.boot_ms(), 0.0, 0.0, yaw, 0.0, 0.0, self.yaw_rate)
        if msg_id == MSG_VFR_HUD:
            v = float(w.speed_mps[0])
            thr = 0 if w.brake[0] else int(min(max(float(w.accel_cmd_mps2[0]), 0.0) * 50, 100))
            heading = int(round(math.degrees(yaw))) % 360
            return m.VfrHud(v, v, heading, thr, w.runway.elevation_m, 0.0)
        if msg_id == MSG_GPS_RAW_INT:
            v = float(w.speed_mps[0])
            if not gps_ok:
                return m.GpsRawInt(self.unix_us(), 1, 0, 0, 0, 65535, 65535, 0, 65535, 0, 0)
            return m.GpsRawInt(
                self.unix_us(),
                3,
                int(round(lat * 1e7)),
                int(round(lon * 1e7)),
                alt_mm,
                80,
                120,
                int(round(v * 100)),
                hdg_cdeg,
                14,
                700,
            )
        if msg_id == MSG_SYSTEM_TIME:
            return m.SystemTimeMsg(self.unix_us(), self.boot_ms())
        if msg_id == MSG_EKF_STATUS_REPORT:
            if gps_ok:
                return m.EkfStatusReport(EKF_HEALTHY, 0.05, 0.04, 0.05, 0.02, 0.0)
            return m.EkfStatusReport(EKF_NO_GPS, 0.5, 1.2, 0.1, 0.02, 0.0)
        raise KeyError(msg_id)

    def estimator(self, nan: bool = False) -> tuple[m.OutMessage, ...]:
        """The learned component's latest output on the wire (NaN when ``nan``)."""
        w, mp = self.world, self.mapping
        if mp.steer_name is not None:  # a steering-angle estimator (the ADS), degrees
            sa = math.nan if nan else math.degrees(float(w.sa_est_rad[0]))
            return (m.NamedValueFloat(self.boot_ms(), mp.steer_name, sa),)
        cte = math.nan if nan else float(w.cte_est_m[0])
        he = math.nan if nan else mp.he_to_wire(float(w.he_est_rad[0]))
        tb = self.boot_ms()
        if mp.transport is EstimatorTransport.DEBUG_VECT:
            return (m.DebugVect(mp.debug_vect_name, tb * 1000, cte, he, 0.0),)
        return (m.NamedValueFloat(tb, mp.cte_name, cte), m.NamedValueFloat(tb, mp.he_name, he))
