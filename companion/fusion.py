"""Fusion of autopilot telemetry into the runway-frame state the safety metric is computed on.

Two constant-velocity Kalman filters (filterpy's equations written out in floats, see
``_Channel``), independent because lateral position and
heading are measured by different sensors:

- lateral: x = [cte_m, cte_rate_mps], fed by GLOBAL_POSITION_INT (position through the
  centerline's cursor, geometry/: a runway or a track, followed continuously along the path;
  velocity projected on the left normal of the local tangent), z = [cte, cte_rate];
- heading: x = [he_rad, he_rate_radps], fed, while the vehicle rolls faster than
  ``course_min_speed_mps``, by its course over ground (GLOBAL_POSITION_INT velocity: a taxiing
  vehicle on its wheels does not crab, and an EKF's yaw can be degrees off: ArduRover SITL's
  read 1-2 deg from the true yaw, its track 0.25 deg, docs/SITL.md), else by ATTITUDE yaw,
  else GLOBAL_POSITION_INT hdg, else VFR_HUD heading (a lower-priority source is used only
  while the better one is silent, because the sources are correlated and must not be
  double-counted).

Positions are fused only while the autopilot reports a 3D GPS fix (GPS_RAW_INT ``fix_type``
>= 3, :meth:`Fusion.on_gps_fix`): before its first fix ArduPilot dead-reckons from an
arbitrary origin (SITL sends positions a few metres from 0 N 0 E with ``fix_type`` 0), which
is no position on the runway. Positions fused before the first GPS report turned out to be
"no fix" are forgotten and the filter starts on the first real fix, silently: acquiring a fix
is not a divergence. Without any GPS report (logs without GPS_RAW_INT) every position is used.

Outliers (GPS glitches) are gated by the Mahalanobis distance of the innovation and counted;
``max_rejects`` consecutive rejections mean the filter, not the sensor, is wrong: it is reset to
the measurement and the reset is reported (FUSION_DIVERGED). Between fixes the state is coasted
(:meth:`Fusion.state_at` propagates mean and covariance to the cycle time without touching the
filter), so the covariance grows through dropouts until ``coast_s`` makes the state invalid.
"""

from __future__ import annotations

import math
from enum import Enum

import numpy as np

from companion.config import FusionConfig
from companion.decisions import FusedState
from geometry import Centerline

_NS = 1e-9
_HEADING_SOURCE_TIMEOUT_NS = 1_000_000_000  # a better heading source silent this long -> next
_INIT_RATE_SD_RADPS = math.radians(10.0)
GPS_3D_FIX = 3  # GPS_FIX_TYPE_3D_FIX; DGPS, RTK float/fixed, static and PPP are above


class HeadingSource(Enum):
    """Heading sources by priority (lower value = preferred)."""

    COURSE = 0  # course over ground, while moving (module docstring)
    ATTITUDE = 1
    POSITION = 2
    HUD = 3


_RANK = {src: src.value for src in HeadingSource}


class FixOutcome(Enum):
    ACCEPTED = "accepted"
    REJECTED = "rejected"  # gated out as an outlier
    RESET = "reset"  # too many rejections in a row: filter re-initialised on this fix
    IGNORED = "ignored"  # out of order or not finite


class _Channel:
    """One 2-state constant-velocity filter with gating, counters and its own time.

    The maths is filterpy's ``KalmanFilter`` (predict ``P = F P F' + Q``; update with the
    Joseph form ``P = (I - KH) P (I - KH)' + K R K'``) written out in floats for the two
    measurement models used here, H = I (2-D) and H = [1 0] (1-D): it runs on every sample
    and filterpy's generic numpy code (deep copies, ``inv``, small matmuls) cost ~10x more.
    Q is piecewise-constant white acceleration of variance ``accel_var``.
    """

    def __init__(
        self, accel_var: float, R: np.ndarray, H: np.ndarray, gate: float, max_rejects: int
    ):
        self.dim_z = int(H.shape[0])
        if self.dim_z == 2:
            if not np.array_equal(H, np.eye(2)):
                raise ValueError(f"_Channel: 2-D measurements need H = I, found {H.tolist()}")
        elif not np.array_equal(H, np.array([[1.0, 0.0]])):
            raise ValueError(f"_Channel: 1-D measurements need H = [1 0], found {H.tolist()}")
        R = np.asarray(R, dtype=np.float64)
        self.R = R
        self._r = tuple(float(v) for v in R.ravel())  # r00 (, r01, r10, r11)
        # State mean and covariance as floats: x = [x0, x1], P = [[p00, p01], [p10, p11]].
        self.x0 = self.x1 = 0.0
        self.p00, self.p01, self.p10, self.p11 = 1.0, 0.0, 0.0, 1.0
        self.accel_var = accel_var
        self.gate2 = gate * gate
        self.max_rejects = max_rejects
        self.t_ns: int | None = None  # filter time (last predict)
        self.last_accept_ns: int | None = None
        self.consecutive_rejects = 0
        self.rejected = 0
        self.resets = 0
        self.last_reject_ns: int | None = None
        self.last_reset_ns: int | None = None

    @property
    def initialised(self) -> bool:
        return self.t_ns is not None

    def forget(self) -> None:
        """Back to uninitialised (the next measurement starts the filter); counters kept."""
        self.t_ns = None
        self.last_accept_ns = None
        self.consecutive_rejects = 0

    def _init(self, t_ns: int, z0: float, z1: float | None, P0) -> None:
        self.x0 = z0
        self.x1 = 0.0 if z1 is None else z1
        self.p00, self.p01, self.p10, self.p11 = P0
        self.t_ns = t_ns
        self.last_accept_ns = t_ns
        self.consecutive_rejects = 0

    def step(self, t_ns: int, z0: float, z1: float | None, P0, wrap: bool = False) -> FixOutcome:
        """Predict to ``t_ns``, gate, update. ``z1`` None for a 1-D measurement (H = [1 0]);
        ``P0`` the initial covariance (p00, p01, p10, p11); ``wrap``: z0 is an angle."""
        if not (math.isfinite(z0) and (z1 is None or math.isfinite(z1))):
            return FixOutcome.IGNORED
        if self.t_ns is None:
            self._init(t_ns, z0, z1, P0)
            return FixOutcome.ACCEPTED
        if t_ns < self.t_ns:
            return FixOutcome.IGNORED
        dt = (t_ns - self.t_ns) * _NS
        if dt > 0.0:
            self._predict(dt)
            self.t_ns = t_ns
        if wrap:  # put the measured angle on the same branch as the estimate
            z0 = self.x0 + math.remainder(z0 - self.x0, 2.0 * math.pi)
        d2 = self._mahalanobis2(z0, z1)
        if not math.isfinite(d2) or d2 > self.gate2:
            self.rejected += 1
            self.consecutive_rejects += 1
            self.last_reject_ns = t_ns
            if self.consecutive_rejects >= self.max_rejects or not math.isfinite(d2):
                self._init(t_ns, z0, z1, P0)
                self.resets += 1
                self.last_reset_ns = t_ns
                return FixOutcome.RESET
            return FixOutcome.REJECTED
        if z1 is None:
            self._update1(z0)
        else:
            self._update2(z0, z1)
        self.consecutive_rejects = 0
        self.last_accept_ns = t_ns
        return FixOutcome.ACCEPTED

    def _predict(self, dt: float) -> None:
        # x = F x, P = F P F' + Q with F = [[1, dt], [0, 1]].
        p00, p01, p10, p11 = self.p00, self.p01, self.p10, self.p11
        self.x0 = self.x0 + dt * self.x1
        a = self.accel_var
        dt2 = dt * dt
        f00 = p00 + dt * p10  # F P
        f01 = p01 + dt * p11
        q01 = a * (dt2 * dt / 2.0)
        self.p00 = (f00 + dt * f01) + a * (dt2 * dt2 / 4.0)
        self.p01 = f01 + q01
        self.p10 = (p10 + dt * p11) + q01
        self.p11 = p11 + a * dt2

    def _update1(self, z0: float) -> None:
        # H = [1 0]: S = p00 + r, K = P H' / S, Joseph form with I - K H = [[1-k0, 0], [-k1, 1]].
        p00, p01, p10, p11 = self.p00, self.p01, self.p10, self.p11
        r = self._r[0]
        y = z0 - self.x0
        si = 1.0 / (p00 + r)
        k0 = p00 * si
        k1 = p10 * si
        self.x0 = self.x0 + k0 * y
        self.x1 = self.x1 + k1 * y
        a00 = 1.0 - k0
        a10 = -k1
        # A P, then (A P) A' + K r K'.
        b00 = a00 * p00
        b01 = a00 * p01
        b10 = a10 * p00 + p10
        b11 = a10 * p01 + p11
        self.p00 = b00 * a00 + k0 * r * k0
        self.p01 = (b00 * a10 + b01) + k0 * r * k1
        self.p10 = b10 * a00 + k1 * r * k0
        self.p11 = (b10 * a10 + b11) + k1 * r * k1

    def _update2(self, z0: float, z1: float) -> None:
        # H = I: S = P + R, K = P S^-1, Joseph form with A = I - K.
        p00, p01, p10, p11 = self.p00, self.p01, self.p10, self.p11
        r00, r01, r10, r11 = self._r
        y0 = z0 - self.x0
        y1 = z1 - self.x1
        s00, s01, s10, s11 = p00 + r00, p01 + r01, p10 + r10, p11 + r11
        det = s00 * s11 - s01 * s10
        i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det
        k00 = p00 * i00 + p01 * i10
        k01 = p00 * i01 + p01 * i11
        k10 = p10 * i00 + p11 * i10
        k11 = p10 * i01 + p11 * i11
        self.x0 = self.x0 + (k00 * y0 + k01 * y1)
        self.x1 = self.x1 + (k10 * y0 + k11 * y1)
        a00, a01, a10, a11 = 1.0 - k00, -k01, -k10, 1.0 - k11
        b00 = a00 * p00 + a01 * p10  # A P
        b01 = a00 * p01 + a01 * p11
        b10 = a10 * p00 + a11 * p10
        b11 = a10 * p01 + a11 * p11
        c00 = k00 * r00 + k01 * r10  # K R
        c01 = k00 * r01 + k01 * r11
        c10 = k10 * r00 + k11 * r10
        c11 = k10 * r01 + k11 * r11
        self.p00 = (b00 * a00 + b01 * a01) + (c00 * k00 + c01 * k01)
        self.p01 = (b00 * a10 + b01 * a11) + (c00 * k10 + c01 * k11)
        self.p10 = (b10 * a00 + b11 * a01) + (c10 * k00 + c11 * k01)
        self.p11 = (b10 * a10 + b11 * a11) + (c10 * k10 + c11 * k11)

    def _mahalanobis2(self, z0: float, z1: float | None) -> float:
        """Squared Mahalanobis distance of the innovation (S = P + R)."""
        r = self._r
        y0 = z0 - self.x0
        s00 = self.p00 + r[0]
        if z1 is None:
            return y0 * y0 / s00 if s00 > 0.0 else math.inf
        y1 = z1 - self.x1
        s01 = self.p01 + r[1]
        s11 = self.p11 + r[3]
        det = s00 * s11 - s01 * s01
        if not det > 0.0:
            return math.inf
        return (y0 * y0 * s11 - 2.0 * y0 * y1 * s01 + y1 * y1 * s00) / det

    def at(self, t_ns: int) -> tuple[float, float, float]:
        """(value, rate, variance of value) propagated to ``t_ns`` without changing the filter."""
        x0, x1 = self.x0, self.x1
        dt = max(0.0, (t_ns - self.t_ns) * _NS) if self.t_ns is not None else 0.0
        if dt == 0.0:
            return x0, x1, self.p00
        # P00 of F P F' + Q, written out: a cycle must not allocate matrices it does not need.
        dt2 = dt * dt
        p00 = (
            self.p00
            + dt * (self.p01 + self.p10)
            + dt2 * self.p11
            + self.accel_var * dt2 * dt2 / 4.0
        )
        return x0 + dt * x1, x1, p00


class Fusion:
    """Runway-frame state from position fixes and heading samples (module docstring)."""

    def __init__(self, runway: Centerline, cfg: FusionConfig) -> None:
        self.runway = runway
        self.cfg = cfg
        # The cursor follows the vehicle along the path; it holds the local tangent's heading
        # (and its sin/cos) at the last fix. A runway's is constant.
        self._cursor = runway.cursor()
        rp = cfg.gps_sigma_m**2
        rv = cfg.gps_vel_sigma_mps**2
        rh = math.radians(cfg.heading_sigma_deg) ** 2
        self._lat = _Channel(
            cfg.lateral_accel_sigma_mps2**2,
            np.diag([rp, rv]),
            np.eye(2),
            cfg.gate_sigma,
            cfg.max_rejects,
        )
        self._hdg = _Channel(
            math.radians(cfg.yaw_accel_sigma_degps2) ** 2,
            np.array([[rh]]),
            np.array([[1.0, 0.0]]),
            cfg.gate_sigma,
            cfg.max_rejects,
        )
        self._P0_lat = (rp, 0.0, 0.0, rv)  # initial covariances (p00, p01, p10, p11)
        self._P0_hdg = (rh, 0.0, 0.0, _INIT_RATE_SD_RADPS**2)
        self._source_t: list[int | None] = [None] * len(HeadingSource)
        self._course_min_speed = cfg.course_min_speed_mps
        self._coast_ns = int(cfg.coast_s * 1e9)
        self._max_cte_var = cfg.max_cte_sd_m**2
        self.along_m = math.nan
        self.along_rate_mps = 0.0
        self.speed_mps = math.nan
        self._fix_t_ns: int | None = None
        self._rx_ns: int | None = None
        self.last_outcome: FixOutcome | None = None
        self.gps_fix: bool | None = None  # None: no GPS report heard (every position is used)
        self.fix_acquired_ns: int | None = None  # first 3D fix after a start without one
        self.positions_without_fix = 0

    # -- counters for health ------------------------------------------------------------------
    @property
    def rejected(self) -> int:
        return self._lat.rejected + self._hdg.rejected

    @property
    def resets(self) -> int:
        return self._lat.resets + self._hdg.resets

    @property
    def last_reject_ns(self) -> int | None:
        return _latest(self._lat.last_reject_ns, self._hdg.last_reject_ns)

    @property
    def last_reset_ns(self) -> int | None:
        return _latest(self._lat.last_reset_ns, self._hdg.last_reset_ns)

    @property
    def last_rx_ns(self) -> int | None:
        """Time of the last usable position fix received, accepted or gated out (telemetry
        is flowing even while a glitch is being rejected)."""
        return self._rx_ns

    @property
    def last_fix_ns(self) -> int | None:
        """Time of the last accepted (or reset-on) position fix."""
        return self._lat.last_accept_ns

    # -- inputs ---------------------------------------------------------------------------------
    def on_gps_fix(self, t_ns: int, fix_type: int) -> None:
        """GPS_RAW_INT's ``fix_type``: positions are fused only with a 3D fix (module doc)."""
        fix = fix_type >= GPS_3D_FIX
        if fix and self.gps_fix is False and self.fix_acquired_ns is None and self._rx_ns is None:
            self.fix_acquired_ns = t_ns
        if not fix and self.gps_fix is None and self._lat.initialised:
            self._lat.forget()  # what was fused so far came from a receiver without a fix
            self.along_m, self.along_rate_mps, self.speed_mps = math.nan, 0.0, math.nan
            self._fix_t_ns = self._rx_ns = None
        self.gps_fix = fix

    def on_position(
        self,
        t_ns: int,
        lat_deg: float,
        lon_deg: float,
        vn_mps: float,
        ve_mps: float,
        heading_rad: float | None = None,
    ) -> FixOutcome:
        """One GLOBAL_POSITION_INT. Velocities north/east in m/s; heading true, rad, or None.
        Ignored (and counted) while the GPS reports no 3D fix; its heading is still used."""
        if self.gps_fix is False:
            self.positions_without_fix += 1
            self.last_outcome = FixOutcome.IGNORED
            if heading_rad is not None:
                self.on_heading(t_ns, heading_rad, HeadingSource.POSITION)
            return FixOutcome.IGNORED
        cur = self._cursor
        along, cte = cur.project(lat_deg, lon_deg)
        s, c = cur.sin_h, cur.cos_h
        # d(cte)/dt: cte = -c*e + s*n
        out = self._lat.step(t_ns, float(cte), s * vn_mps - c * ve_mps, self._P0_lat)
        self.last_outcome = out
        if out is not FixOutcome.IGNORED:
            self._rx_ns = t_ns
        if out is not FixOutcome.IGNORED and out is not FixOutcome.REJECTED:
            self.along_m = float(along)
            self.along_rate_mps = s * ve_mps + c * vn_mps
            self.speed_mps = math.hypot(vn_mps, ve_mps)
            self._fix_t_ns = t_ns
        if (
            self._course_min_speed > 0.0
            and out is not FixOutcome.IGNORED
            and math.hypot(vn_mps, ve_mps) >= self._course_min_speed
        ):
            self.on_heading(t_ns, math.atan2(ve_mps, vn_mps), HeadingSource.COURSE)
        if heading_rad is not None:
            self.on_heading(t_ns, heading_rad, HeadingSource.POSITION)
        return out

    def on_heading(self, t_ns: int, heading_rad: float, source: HeadingSource) -> FixOutcome:
        """One true heading (clockwise from north, rad) from ``source``."""
        rank = _RANK[source]  # Enum.value is a descriptor call; this runs per sample
        source_t = self._source_t
        for better in range(rank):
            t = source_t[better]
            if t is not None and t_ns - t < _HEADING_SOURCE_TIMEOUT_NS:
                return FixOutcome.IGNORED
        he = self._cursor.heading_error(heading_rad)
        out = self._hdg.step(t_ns, he, None, self._P0_hdg, wrap=True)
        if out is not FixOutcome.IGNORED:
            source_t[rank] = t_ns
        return out

    def on_groundspeed(self, t_ns: int, speed_mps: float) -> None:
        """VFR_HUD ground speed: used only while no position fix gives one."""
        if self._fix_t_ns is None and math.isfinite(speed_mps):
            self.speed_mps = speed_mps

    # -- output ---------------------------------------------------------------------------------
    def validity_at(self, t_ns: int) -> tuple[bool, float]:
        """``(state.valid, state.cte_var_m2)`` of :meth:`state_at` (``t_ns``), computed the
        same way without building the state (the core's health poll reads only these)."""
        lat, hdg = self._lat, self._hdg
        if not lat.initialised:
            return False, math.inf
        cte, _, cte_var = lat.at(t_ns)
        he = math.remainder(hdg.at(t_ns)[0], 2.0 * math.pi) if hdg.initialised else math.nan
        return self._valid(t_ns, cte, he, cte_var), cte_var

    def _valid(self, t_ns: int, cte: float, he: float, cte_var: float) -> bool:
        lat = self._lat
        fresh = lat.last_accept_ns is not None and t_ns - lat.last_accept_ns <= self._coast_ns
        return (
            fresh
            and self._hdg.initialised
            and math.isfinite(cte)
            and math.isfinite(he)
            and cte_var <= self._max_cte_var
        )

    def state_at(self, t_ns: int) -> FusedState:
        """The fused state propagated to ``t_ns`` (valid: a recent fix and a heading exist)."""
        lat, hdg = self._lat, self._hdg
        if not lat.initialised:
            return FusedState(
                t_ns,
                False,
                math.nan,
                math.nan,
                math.nan,
                math.nan,
                math.nan,
                self.speed_mps,
                math.inf,
                math.inf,
            )
        cte, cte_rate, cte_var = lat.at(t_ns)
        if hdg.initialised:
            he, he_rate, he_var = hdg.at(t_ns)
            he = math.remainder(he, 2.0 * math.pi)
        else:
            he, he_rate, he_var = math.nan, math.nan, math.inf
        valid = self._valid(t_ns, cte, he, cte_var)
        along = self.along_m
        if self._fix_t_ns is not None and t_ns > self._fix_t_ns:
            along = along + self.along_rate_mps * (t_ns - self._fix_t_ns) * _NS
            if self.runway.closed:
                along %= self.runway.length_m
        return FusedState(
            t_ns, valid, along, cte, cte_rate, he, he_rate, self.speed_mps, cte_var, he_var
        )


def _latest(a: int | None, b: int | None) -> int | None:
    if a is None:
        return b
    if b is None:
        return a
    return max(a, b)
