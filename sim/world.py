"""The taxiing world: N aircraft on one runway, stepped together (numpy arrays of shape (N,)).

One implementation serves the dataset generator (N = number of scenarios, vectorised over
episodes) and the live MAVLink emulator (N = 1, stepped in real time).

API
---
``TaxiWorld(scenarios, runway=KMWH_04, seed=0, config=WorldConfig(), indices=None)``
    ``scenarios``: sequence of :class:`companion.scenario.Scenario` (one per vehicle).
    ``seed``: dataset seed; vehicle i draws its randomness from ``(seed, indices[i])`` only
    (``indices`` defaults to ``0..N-1``), so its trajectory does not depend on its neighbours.
    Construction performs the control tick at t = 0: an estimate and a command exist at once.

``step()``
    Advance every vehicle by ``config.dt_s`` (20 Hz default). On control ticks (every
    ``config.control_period_s``, 1 s default) the estimator produces a new output and the
    controller a new steering/throttle command.

State after any ``step()`` (all arrays shape (N,), SI units, signs of geometry/runway.py):
    ``t_s`` (float, shared clock), ``step_count`` (int),
    ``along_m``, ``cte_m``, ``he_rad``, ``speed_mps``, ``steer_rad`` (> 0 left),
    ``distance_m`` (covered since start), ``taxi_distance_m`` (this episode's goal, along the
    runway: ``config.taxi_distance_m`` with a per-episode jitter), ``heading_rad`` (true, clockwise from north),
    ``lat_lon()`` -> (lat_deg, lon_deg) arrays via ``runway.from_runway``,
    ``cte_est_m``, ``he_est_rad``: the latest estimator output,
    ``n_estimates`` (int count of outputs so far), ``new_estimate`` (bool: produced by the
    last ``step()``), ``done`` (bool: taxi distance covered; a done vehicle is frozen).
    ``perception.state`` holds the failure state (``locked``, ``lock_offset_m``, ``burst_rad``,
    ``lock_count``, ``burst_count``).

Per-vehicle overrides (bool arrays the emulator may set at any time):
    ``brake[i] = True``: throttle cut, the vehicle coasts to a stop as ArduPilot's do (sim/stops.py:
    after ``coast[i].dead_s`` the speed decays with time constant ``coast[i].tau_s``), steering
    centred (Rover HOLD, disarm). ``begin_stop(i, coast)`` sets both. ``stopped`` tells when
    speed has reached 0.
    ``pilot[i] = True``: a simulated pilot steers on the TRUE cte/he (same law, evaluated every
    integration step, i.e. continuously) instead of the estimator. The estimator keeps running
    (its outputs are still reported). The pilot's reaction time is NOT modelled here: the
    emulator sets ``pilot`` when the delayed pilot takes over.

Determinism: same scenarios, seed, indices and config give identical arrays, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from companion.scenario import Scenario
from geometry import KMWH_04, Runway, wrap_angle
from sim.controller import ControllerParams, rate_limited, steering_command_rad, throttle_accel_mps2
from sim.errors import SimError
from sim.perception import NoiseSource, PerceptionModel, PerceptionParams
from sim.stops import Coast, stop_accel


@dataclass(frozen=True)
class WorldConfig:
    """Integration, control and episode settings. Seconds, metres."""

    dt_s: float = 0.05
    control_period_s: float = 1.0
    wheelbase_m: float = 5.0
    start_speed_mps: float = 5.0
    start_along_m: float = 200.0
    taxi_distance_m: float = 1000.0
    taxi_distance_jitter: float = 0.12  # per episode, uniform within +-12 % (run lengths vary)
    controller: ControllerParams = field(default_factory=ControllerParams)
    perception: PerceptionParams = field(default_factory=PerceptionParams)

    def __post_init__(self) -> None:
        if not (0.0 < self.dt_s <= 0.05):
            raise SimError(f"dt_s = {self.dt_s}: expected 0 < dt_s <= 0.05 (20 Hz or finer)")
        ratio = self.control_period_s / self.dt_s
        if self.control_period_s <= 0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise SimError(
                f"control_period_s = {self.control_period_s}: expected a positive multiple of "
                f"dt_s = {self.dt_s}"
            )
        if not (0.0 <= self.taxi_distance_jitter < 1.0):
            raise SimError(
                f"taxi_distance_jitter = {self.taxi_distance_jitter}: expected in [0, 1)"
            )
        if self.taxi_distance_m <= 0:
            raise SimError(f"taxi_distance_m = {self.taxi_distance_m}: expected > 0")

    @property
    def steps_per_control(self) -> int:
        return round(self.control_period_s / self.dt_s)


class TaxiWorld:
    """Vectorised taxi simulation; see the module docstring for the API."""

    def __init__(
        self,
        scenarios: Sequence[Scenario],
        runway: Runway = KMWH_04,
        seed: int = 0,
        config: WorldConfig | None = None,
        indices: Sequence[int] | np.ndarray | None = None,
    ) -> None:
        if len(scenarios) == 0:
            raise SimError("TaxiWorld needs at least one scenario")
        self.config = cfg = config or WorldConfig()
        self.runway = runway
        self.scenarios = tuple(scenarios)
        n = len(scenarios)
        self.n = n
        idx = np.arange(n) if indices is None else np.asarray(indices, dtype=np.int64)
        if idx.shape != (n,):
            raise SimError(f"indices: expected {n} entries, found shape {idx.shape}")
        self.period = np.array([int(s.period) for s in scenarios], dtype=np.int64)
        self.cloud = np.array([int(s.cloud) for s in scenarios], dtype=np.int64)
        self.t_s = 0.0
        self.step_count = 0
        self.along_m = np.full(n, cfg.start_along_m)
        self.cte_m = np.array([s.start_cte_m for s in scenarios], dtype=float)
        self.he_rad = np.array([s.start_he_rad for s in scenarios], dtype=float)
        self.speed_mps = np.full(n, cfg.start_speed_mps)
        self.steer_rad = np.zeros(n)
        self.steer_cmd_rad = np.zeros(n)
        self.accel_cmd_mps2 = np.zeros(n)
        self.distance_m = np.zeros(n)
        self.done = np.zeros(n, bool)
        self.brake = np.zeros(n, bool)
        self.coast = [Coast()] * n  # how each vehicle stops once brake is set (sim/stops.py)
        self._brake_t0 = np.full(n, np.nan)  # when the current stop began (NaN: none)
        self.pilot = np.zeros(n, bool)
        self.n_estimates = np.zeros(n, np.int64)
        self.new_estimate = np.zeros(n, bool)
        noise = NoiseSource(seed, idx)
        self.perception = PerceptionModel(cfg.perception, self.period, self.cloud, noise)
        self.taxi_distance_m = cfg.taxi_distance_m * (
            1.0 + cfg.taxi_distance_jitter * (2.0 * noise.static_uniform[:, 0] - 1.0)
        )
        self.perception.advance(cfg.dt_s, self.cte_m, ~self.done)  # stationary start
        self.cte_est_m = np.zeros(n)
        self.he_est_rad = np.zeros(n)
        self._control_tick()

    # -- derived state ------------------------------------------------------------------------
    @property
    def heading_rad(self) -> np.ndarray:
        """True heading, rad clockwise from north, in [0, 2 pi); shape (N,)."""
        return self.runway.heading_from_error(self.he_rad)

    @property
    def stopped(self) -> np.ndarray:
        """Vehicles at rest (speed 0); shape (N,)."""
        return self.speed_mps <= 0.0

    def lat_lon(self) -> tuple[np.ndarray, np.ndarray]:
        """WGS84 (lat_deg, lon_deg) of every vehicle; shape (N,) each."""
        lat, lon = self.runway.from_runway(self.along_m, self.cte_m)
        return np.atleast_1d(lat), np.atleast_1d(lon)

    def begin_stop(self, i: int, coast: Coast) -> None:
        """Vehicle ``i`` cuts its throttle and coasts as ``coast`` says (a HOLD, a disarm)."""
        self.coast[i] = coast
        self.brake[i] = True

    # -- stepping -----------------------------------------------------------------------------
    def _accel(self) -> np.ndarray:
        """Longitudinal acceleration this step: the throttle command, or the coast of a
        stopping vehicle (sim/stops.py) after its dead time."""
        return stop_accel(
            self.t_s, self.brake, self._brake_t0, self.coast, self.speed_mps, self.accel_cmd_mps2
        )

    def _control_tick(self) -> None:
        active = ~self.done
        est_c, est_h = self.perception.estimate(self.cte_m, self.he_rad)
        self.cte_est_m = np.where(active, est_c, self.cte_est_m)
        self.he_est_rad = np.where(active, est_h, self.he_est_rad)
        self.n_estimates += active
        self.new_estimate = active.copy()
        cmd = steering_command_rad(self.config.controller, self.cte_est_m, self.he_est_rad)
        self.steer_cmd_rad = np.where(active, cmd, self.steer_cmd_rad)
        acc = throttle_accel_mps2(self.config.controller, self.speed_mps)
        self.accel_cmd_mps2 = np.where(active, acc, self.accel_cmd_mps2)

    def step(self) -> None:
        """Advance all vehicles by one integration step ``config.dt_s``."""
        cfg, ctl = self.config, self.config.controller
        dt = cfg.dt_s
        active = ~self.done
        self.new_estimate = np.zeros(self.n, bool)
        # Overrides act continuously (a pilot's hands, the brake), not at the control rate.
        target = self.steer_cmd_rad
        if self.pilot.any():
            target = np.where(
                self.pilot, steering_command_rad(ctl, self.cte_m, self.he_rad), target
            )
        if self.brake.any():
            target = np.where(self.brake & ~self.pilot, 0.0, target)
        steer = rate_limited(self.steer_rad, target, math.radians(ctl.max_steer_rate_deg_s), dt)
        accel = self._accel()
        v0 = self.speed_mps
        v1 = np.maximum(v0 + accel * dt, 0.0)
        v = 0.5 * (v0 + v1)
        # Kinematic bicycle in the runway frame (x along, y = cte to the left, yaw = he).
        he_rate = v / cfg.wheelbase_m * np.tan(steer)
        he_mid = self.he_rad + 0.5 * he_rate * dt
        d_along = v * np.cos(he_mid) * dt
        d_cte = v * np.sin(he_mid) * dt
        self.steer_rad = np.where(active, steer, self.steer_rad)
        self.speed_mps = np.where(active, v1, self.speed_mps)
        self.he_rad = np.where(active, wrap_angle(self.he_rad + he_rate * dt), self.he_rad)
        self.along_m = np.where(active, self.along_m + d_along, self.along_m)
        self.cte_m = np.where(active, self.cte_m + d_cte, self.cte_m)
        self.distance_m = np.where(active, self.distance_m + v * dt, self.distance_m)
        self.step_count += 1
        self.t_s = self.step_count * dt
        self.perception.advance(dt, self.cte_m, active)
        if self.step_count % cfg.steps_per_control == 0:
            self._control_tick()
        self.done = self.done | (self.along_m - cfg.start_along_m >= self.taxi_distance_m)

    def run_until_done(self, max_time_s: float = 3600.0) -> None:
        """Step until every vehicle is done (or ``max_time_s``), for offline use."""
        while not self.done.all() and self.t_s < max_time_s:
            self.step()
