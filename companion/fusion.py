"""Fusion of autopilot telemetry into the runway-frame state the safety metric is computed on.

Two constant-velocity filterpy Kalman filters, independent because lateral position and
heading are measured by different sensors:

- lateral: x = [cte_m, cte_rate_mps], fed by GLOBAL_POSITION_INT (position through
  companion.geometry, velocity projected on the runway's left normal), z = [cte, cte_rate];
- heading: x = [he_rad, he_rate_radps], fed by ATTITUDE yaw, else GLOBAL_POSITION_INT hdg,
  else VFR_HUD heading (a lower-priority source is used only while the better one is silent,
  because the sources are correlated and must not be double-counted).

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
from filterpy.kalman import KalmanFilter

from companion.config import FusionConfig
from companion.decisions import FusedState
from companion.geometry import Runway

_NS = 1e-9
_HEADING_SOURCE_TIMEOUT_NS = 1_000_000_000  # a better heading source silent this long -> next
_INIT_RATE_SD_RADPS = math.radians(10.0)


class HeadingSource(Enum):
    """Heading sources by priority (lower value = preferred)."""

    ATTITUDE = 0
    POSITION = 1
    HUD = 2


class FixOutcome(Enum):
    ACCEPTED = "accepted"
    REJECTED = "rejected"  # gated out as an outlier
    RESET = "reset"  # too many rejections in a row: filter re-initialised on this fix
    IGNORED = "ignored"  # out of order or not finite


def _cv_matrices(dt: float, accel_var: float) -> tuple[np.ndarray, np.ndarray]:
    # Constant velocity with piecewise-constant white acceleration of variance accel_var.
    F = np.array([[1.0, dt], [0.0, 1.0]])
    dt2 = dt * dt
    Q = accel_var * np.array([[dt2 * dt2 / 4.0, dt2 * dt / 2.0], [dt2 * dt / 2.0, dt2]])
    return F, Q


class _Channel:
    """One 2-state filter with gating, counters and its own time."""

    def __init__(
        self, accel_var: float, R: np.ndarray, H: np.ndarray, gate: float, max_rejects: int
    ):
        self.kf = KalmanFilter(dim_x=2, dim_z=H.shape[0])
        self.kf.H = H
        self.kf.R = R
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

    def _init(self, t_ns: int, z: np.ndarray, P0: np.ndarray) -> None:
        kf = self.kf
        x = np.zeros((2, 1))
        x[: z.shape[0], 0] = z[:, 0]
        kf.x = x
        kf.P = P0.copy()
        self.t_ns = t_ns
        self.last_accept_ns = t_ns
        self.consecutive_rejects = 0

    def step(self, t_ns: int, z: np.ndarray, P0: np.ndarray, wrap: bool = False) -> FixOutcome:
        """Predict to ``t_ns``, gate, update. ``z`` shape (dim_z, 1). ``wrap``: z[0] is an angle."""
        if not np.all(np.isfinite(z)):
            return FixOutcome.IGNORED
        if self.t_ns is None:
            self._init(t_ns, z, P0)
            return FixOutcome.ACCEPTED
        if t_ns < self.t_ns:
            return FixOutcome.IGNORED
        kf = self.kf
        dt = (t_ns - self.t_ns) * _NS
        if dt > 0.0:
            F, Q = _cv_matrices(dt, self.accel_var)
            kf.predict(F=F, Q=Q)
            self.t_ns = t_ns
        if wrap:  # put the measured angle on the same branch as the estimate
            z = z.copy()
            z[0, 0] = kf.x[0, 0] + math.remainder(z[0, 0] - kf.x[0, 0], 2.0 * math.pi)
        d2 = self._mahalanobis2(z)
        if not math.isfinite(d2) or d2 > self.gate2:
            self.rejected += 1
            self.consecutive_rejects += 1
            self.last_reject_ns = t_ns
            if self.consecutive_rejects >= self.max_rejects or not math.isfinite(d2):
                self._init(t_ns, z, P0)
                self.resets += 1
                self.last_reset_ns = t_ns
                return FixOutcome.RESET
            return FixOutcome.REJECTED
        kf.update(z)
        self.consecutive_rejects = 0
        self.last_accept_ns = t_ns
        return FixOutcome.ACCEPTED

    def _mahalanobis2(self, z: np.ndarray) -> float:
        """Squared Mahalanobis distance of the innovation, written out for H = I (2-D) or
        H = [1 0] (1-D): this runs on every sample, and numpy's generic solve costs ~10x more."""
        x, P, R = self.kf.x, self.kf.P, self.kf.R
        y0 = z[0, 0] - x[0, 0]
        s00 = P[0, 0] + R[0, 0]
        if z.shape[0] == 1:
            return y0 * y0 / s00 if s00 > 0.0 else math.inf
        y1 = z[1, 0] - x[1, 0]
        s01 = P[0, 1] + R[0, 1]
        s11 = P[1, 1] + R[1, 1]
        det = s00 * s11 - s01 * s01
        if not det > 0.0:
            return math.inf
        return float((y0 * y0 * s11 - 2.0 * y0 * y1 * s01 + y1 * y1 * s00) / det)

    def at(self, t_ns: int) -> tuple[float, float, float]:
        """(value, rate, variance of value) propagated to ``t_ns`` without changing the filter."""
        kf = self.kf
        x0, x1 = float(kf.x[0, 0]), float(kf.x[1, 0])
        P = kf.P
        dt = max(0.0, (t_ns - self.t_ns) * _NS) if self.t_ns is not None else 0.0
        if dt == 0.0:
            return x0, x1, float(P[0, 0])
        # P00 of F P F' + Q, written out: a cycle must not allocate matrices it does not need.
        dt2 = dt * dt
        p00 = P[0, 0] + dt * (P[0, 1] + P[1, 0]) + dt2 * P[1, 1] + self.accel_var * dt2 * dt2 / 4.0
        return x0 + dt * x1, x1, float(p00)


class Fusion:
    """Runway-frame state from position fixes and heading samples (module docstring)."""

    def __init__(self, runway: Runway, cfg: FusionConfig) -> None:
        self.runway = runway
        self.cfg = cfg
        self._sin = math.sin(runway.heading_rad)
        self._cos = math.cos(runway.heading_rad)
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
        self._P0_lat = np.diag([rp, rv])
        self._P0_hdg = np.diag([rh, _INIT_RATE_SD_RADPS**2])
        self._z2 = np.zeros((2, 1))
        self._z1 = np.zeros((1, 1))
        self._source_t: list[int | None] = [None, None, None]
        self.along_m = math.nan
        self.along_rate_mps = 0.0
        self.speed_mps = math.nan
        self._fix_t_ns: int | None = None
        self._rx_ns: int | None = None
        self.last_outcome: FixOutcome | None = None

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
    def on_position(
        self,
        t_ns: int,
        lat_deg: float,
        lon_deg: float,
        vn_mps: float,
        ve_mps: float,
        heading_rad: float | None = None,
    ) -> FixOutcome:
        """One GLOBAL_POSITION_INT. Velocities north/east in m/s; heading true, rad, or None."""
        along, cte = self.runway.to_runway(lat_deg, lon_deg)
        s, c = self._sin, self._cos
        z = self._z2
        z[0, 0] = cte
        z[1, 0] = s * vn_mps - c * ve_mps  # d(cte)/dt: cte = -c*e + s*n
        out = self._lat.step(t_ns, z, self._P0_lat)
        self.last_outcome = out
        if out is not FixOutcome.IGNORED:
            self._rx_ns = t_ns
        if out is not FixOutcome.IGNORED and out is not FixOutcome.REJECTED:
            self.along_m = float(along)
            self.along_rate_mps = s * ve_mps + c * vn_mps
            self.speed_mps = math.hypot(vn_mps, ve_mps)
            self._fix_t_ns = t_ns
        if heading_rad is not None:
            self.on_heading(t_ns, heading_rad, HeadingSource.POSITION)
        return out

    def on_heading(self, t_ns: int, heading_rad: float, source: HeadingSource) -> FixOutcome:
        """One true heading (clockwise from north, rad) from ``source``."""
        for better in range(source.value):
            t = self._source_t[better]
            if t is not None and t_ns - t < _HEADING_SOURCE_TIMEOUT_NS:
                return FixOutcome.IGNORED
        z = self._z1
        z[0, 0] = float(self.runway.heading_error(heading_rad))
        out = self._hdg.step(t_ns, z, self._P0_hdg, wrap=True)
        if out is not FixOutcome.IGNORED:
            self._source_t[source.value] = t_ns
        return out

    def on_groundspeed(self, t_ns: int, speed_mps: float) -> None:
        """VFR_HUD ground speed: used only while no position fix gives one."""
        if self._fix_t_ns is None and math.isfinite(speed_mps):
            self.speed_mps = speed_mps

    # -- output ---------------------------------------------------------------------------------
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
        coast_ns = int(self.cfg.coast_s * 1e9)
        fresh = lat.last_accept_ns is not None and t_ns - lat.last_accept_ns <= coast_ns
        valid = (
            fresh
            and hdg.initialised
            and math.isfinite(cte)
            and math.isfinite(he)
            and cte_var <= self.cfg.max_cte_sd_m**2
        )
        along = self.along_m
        if self._fix_t_ns is not None and t_ns > self._fix_t_ns:
            along = along + self.along_rate_mps * (t_ns - self._fix_t_ns) * _NS
        return FusedState(
            t_ns, valid, along, cte, cte_rate, he, he_rate, self.speed_mps, cte_var, he_var
        )


def _latest(a: int | None, b: int | None) -> int | None:
    if a is None:
        return b
    if b is None:
        return a
    return max(a, b)
