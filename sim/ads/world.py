"""The ADS world: N cars on one closed :class:`geometry.Track`, stepped together.

API
---
``AdsWorld(scenarios, track, seed=0, config=AdsConfig(), indices=None)``
    ``scenarios``: sequence of :class:`sim.ads.scenarios.AdsScenario` (one per car). Car i
    draws its randomness from ``(seed, indices[i])`` only. Every car starts on the centerline
    at its scenario's ``start_frac`` of the lap, heading along the road, at cruise speed.

``step()``
    Advance every car by ``config.dt_s``. Every ``config.estimator_period_s`` the estimator
    produces ``sa_est`` (the learned steering angle) and the car's steering is commanded to it
    (Dave-2 drives end to end: the controller applies the estimate, rate-limited, and holds
    the cruise speed).

Kinematics: a kinematic bicycle in the track's ENU plane (``e``, ``n``, ``heading_rad``
clockwise from north, ``steer_rad`` > 0 left: heading rate = -v tan(steer) / L). After each
step the car is projected on the track continuously (:meth:`geometry.Track.project_enu`):
``along_m``, ``cte_m`` (> 0 left), ``he_rad`` (> 0 nose left), ``curvature_1pm`` of the road
there, ``progress_m`` (along the lap, resets' skips included).

Leaving the track: when the car has been completely off the road (``|cte| > width/2 +
config.car_half_width_m``) for ``config.reset_after_s`` (the time the simulator takes to
notice and stop the run) it is reset, as the Udacity simulator does, at the next waypoint
(reset points every ``config.reset_spacing_m`` along the road): on the centerline, heading
along it, at ``config.reset_speed_mps``, with the estimator's failures cleared (it sees the
road afresh). ``resets`` counts them and ``reset_now`` flags the
cars reset by the last ``step()``. A car is ``done`` once it has covered one lap
(``config.laps``).

Overrides (the emulator's): ``brake[i] = True`` cuts the throttle and the car coasts to a stop
as ArduRover does (sim/stops.py, measured in SITL; ``begin_stop(i, coast)`` sets both) with the
steering centred (Rover HOLD); ``pilot[i] = True``: a human drives, steering the ideal lane
keeper's angle on the TRUE state (Plane MANUAL's pilot, for the emulator's semantics).

Determinism: same scenarios, seed, indices and config give identical arrays, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from geometry import Track
from sim.ads.scenarios import AdsScenario
from sim.ads.steering import SteeringEstimator, SteeringParams
from sim.errors import SimError
from sim.stops import Coast, stop_accel


@dataclass(frozen=True)
class AdsConfig:
    """Integration, control and run settings. Seconds, metres."""

    dt_s: float = 0.05
    estimator_period_s: float = 0.1  # Dave-2 at the camera's 10 Hz
    cruise_mps: float = 10.0
    accel_mps2: float = 2.0
    brake_mps2: float = 4.0  # the cruise controller's deceleration limit (a HOLD coasts)
    max_steer_rate_deg_s: float = 120.0
    car_half_width_m: float = 1.0
    reset_spacing_m: float = 25.0
    reset_speed_mps: float = 5.0
    reset_after_s: float = 1.0
    laps: float = 1.0
    steering: SteeringParams = field(default_factory=SteeringParams)

    def __post_init__(self) -> None:
        if not (0.0 < self.dt_s <= 0.05):
            raise SimError(f"dt_s = {self.dt_s}: expected 0 < dt_s <= 0.05")
        ratio = self.estimator_period_s / self.dt_s
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise SimError(
                f"estimator_period_s = {self.estimator_period_s}: expected a positive multiple "
                f"of dt_s = {self.dt_s}"
            )

    @property
    def steps_per_estimate(self) -> int:
        return round(self.estimator_period_s / self.dt_s)


class AdsWorld:
    """Vectorised lane-keeping simulation; see the module docstring for the API."""

    def __init__(
        self,
        scenarios: Sequence[AdsScenario],
        track: Track,
        seed: int = 0,
        config: AdsConfig | None = None,
        indices: Sequence[int] | np.ndarray | None = None,
    ) -> None:
        if len(scenarios) == 0:
            raise SimError("AdsWorld needs at least one scenario")
        if not track.closed:
            raise SimError(f"the ADS world drives a closed circuit; track {track.name!r} is open")
        self.config = cfg = config or AdsConfig()
        self.track = track
        self.runway = track  # the emulator's name for the path
        self.scenarios = tuple(scenarios)
        n = self.n = len(scenarios)
        idx = np.arange(n) if indices is None else np.asarray(indices, dtype=np.int64)
        if idx.shape != (n,):
            raise SimError(f"indices: expected {n} entries, found shape {idx.shape}")
        self.weather = np.array([int(s.weather) for s in scenarios], np.int64)
        self.intensity_pct = np.array([s.intensity_pct for s in scenarios], float)
        start = np.array([s.start_frac for s in scenarios], float) * track.length_m
        self.t_s = 0.0
        self.step_count = 0
        self.e, self.n_m = track.enu_at(start, np.zeros(n))
        self.e, self.n_m = (
            np.atleast_1d(self.e).astype(float),
            np.atleast_1d(self.n_m).astype(float),
        )
        self.heading_rad = np.atleast_1d(track.heading_at(start)).astype(float)
        self.speed_mps = np.full(n, cfg.cruise_mps)
        self.steer_rad = np.zeros(n)
        self.sa_est_rad = np.zeros(n)
        self.sa_ideal_rad = np.zeros(n)
        self.brake = np.zeros(n, bool)
        self.coast = [Coast()] * n  # how each car stops once brake is set (sim/stops.py)
        self._brake_t0 = np.full(n, np.nan)  # when the current stop began (NaN: none)
        self.pilot = np.zeros(n, bool)
        self.accel_cmd_mps2 = np.zeros(n)
        self.done = np.zeros(n, bool)
        self.resets = np.zeros(n, np.int64)
        self.reset_now = np.zeros(n, bool)
        self.new_estimate = np.zeros(n, bool)
        self.n_estimates = np.zeros(n, np.int64)
        self._k = np.full(n, -1, np.int64)
        self.off_since_s = np.full(n, np.nan)
        self.progress_m = np.zeros(n)
        self._start_along = start
        self.estimator = SteeringEstimator(
            cfg.steering, self.weather, self.intensity_pct, seed, idx
        )
        self._project()
        self._last_along = self.along_m.copy()
        self._estimate()

    # -- derived ------------------------------------------------------------------------------
    def lat_lon(self) -> tuple[np.ndarray, np.ndarray]:
        lat, lon = self.track.frame.from_enu(self.e, self.n_m)
        return np.atleast_1d(lat), np.atleast_1d(lon)

    @property
    def stopped(self) -> np.ndarray:
        return self.speed_mps <= 0.0

    @property
    def off_track_m(self) -> float:
        """|cte| beyond which a car is completely off the road."""
        return self.track.width_m / 2.0 + self.config.car_half_width_m

    def _project(self) -> None:
        tr = self.track
        self._k, self.along_m, self.cte_m, tangent, self.curvature_1pm = tr.project_enu(
            self.e, self.n_m, self._k, tangent=True
        )
        self.he_rad = np.remainder(tangent - self.heading_rad + math.pi, 2 * math.pi) - math.pi

    def _estimate(self) -> None:
        active = ~self.done
        est = self.estimator.estimate(
            self.config.estimator_period_s,
            self.cte_m,
            self.he_rad,
            self.curvature_1pm,
            self.speed_mps,
        )
        from sim.ads.steering import ideal_steer_rad

        ideal = ideal_steer_rad(
            self.config.steering, self.cte_m, self.he_rad, self.curvature_1pm, self.speed_mps
        )
        self.sa_est_rad = np.where(active, est, self.sa_est_rad)
        self.sa_ideal_rad = np.where(active, ideal, self.sa_ideal_rad)
        self.new_estimate = active.copy()
        self.n_estimates += active

    def begin_stop(self, i: int, coast: Coast) -> None:
        """Car ``i`` cuts its throttle and coasts as ``coast`` says (a HOLD, a disarm)."""
        self.coast[i] = coast
        self.brake[i] = True

    # -- stepping -----------------------------------------------------------------------------
    def step(self) -> None:
        cfg = self.config
        dt = cfg.dt_s
        active = ~self.done
        self.new_estimate = np.zeros(self.n, bool)
        self.reset_now = np.zeros(self.n, bool)
        target = self.sa_est_rad
        if self.pilot.any():
            target = np.where(self.pilot, self.sa_ideal_rad, target)
        target = np.where(self.brake & ~self.pilot, 0.0, target)
        rate = math.radians(cfg.max_steer_rate_deg_s) * dt
        steer = self.steer_rad + np.clip(target - self.steer_rad, -rate, rate)
        throttle = np.clip((cfg.cruise_mps - self.speed_mps) / 1.0, -cfg.brake_mps2, cfg.accel_mps2)
        accel = stop_accel(
            self.t_s, self.brake, self._brake_t0, self.coast, self.speed_mps, throttle
        )
        self.accel_cmd_mps2 = accel
        v0 = self.speed_mps
        v1 = np.maximum(v0 + accel * dt, 0.0)
        v = 0.5 * (v0 + v1)
        yaw_rate = -v / cfg.steering.wheelbase_m * np.tan(steer)
        h_mid = self.heading_rad + 0.5 * yaw_rate * dt
        self.e = np.where(active, self.e + v * np.sin(h_mid) * dt, self.e)
        self.n_m = np.where(active, self.n_m + v * np.cos(h_mid) * dt, self.n_m)
        self.heading_rad = np.where(
            active, np.remainder(self.heading_rad + yaw_rate * dt, 2 * math.pi), self.heading_rad
        )
        self.steer_rad = np.where(active, steer, self.steer_rad)
        self.speed_mps = np.where(active, v1, self.speed_mps)
        self._project()
        length = self.track.length_m
        d_along = np.remainder(self.along_m - self._last_along + length / 2, length) - length / 2
        self.progress_m = np.where(active, self.progress_m + d_along, self.progress_m)
        t_next = (self.step_count + 1) * dt
        off = active & (np.abs(self.cte_m) > self.off_track_m)
        self.off_since_s = np.where(
            off, np.where(np.isnan(self.off_since_s), t_next, self.off_since_s), np.nan
        )
        due = off & (t_next - self.off_since_s >= cfg.reset_after_s - 1e-9)
        if due.any():
            self._reset(due)
            self.off_since_s = np.where(due, np.nan, self.off_since_s)
        self._last_along = self.along_m.copy()
        self.step_count += 1
        self.t_s = self.step_count * dt
        if self.step_count % cfg.steps_per_estimate == 0:
            self._estimate()
        self.done = self.done | (self.progress_m >= cfg.laps * length)

    def _reset(self, which: np.ndarray) -> None:
        """Put the cars in ``which`` back on the road at their next reset point."""
        cfg, tr = self.config, self.track
        sp = cfg.reset_spacing_m
        rel = self._start_along + self.progress_m  # unwrapped position along the lap
        target = (np.floor(rel / sp) + 1.0) * sp
        skip = target - rel
        s_new = np.remainder(target, tr.length_m)
        e, n = tr.enu_at(s_new, np.zeros(self.n))
        h = tr.heading_at(s_new)
        self.e = np.where(which, e, self.e)
        self.n_m = np.where(which, n, self.n_m)
        self.heading_rad = np.where(which, h, self.heading_rad)
        self.speed_mps = np.where(which, cfg.reset_speed_mps, self.speed_mps)
        self.steer_rad = np.where(which, 0.0, self.steer_rad)
        self.progress_m = np.where(which, self.progress_m + skip, self.progress_m)
        self._k = np.where(which, -1, self._k)
        self.estimator.clear_failures(which)
        self._project()
        self.resets += which
        self.reset_now = self.reset_now | which

    def run_until_done(self, max_time_s: float = 3600.0) -> None:
        while not self.done.all() and self.t_s < max_time_s:
            self.step()
