"""The steering-angle estimator (the stand-in for Dave-2) and its error model.

The lane keeper a human would be (what Dave-2 was trained to imitate) steers

    sa_ideal = atan(L kappa) - k_he he - atan(k_cte cte / (v + v_soft))

(degrees at the edges; > 0 steers LEFT, i.e. counter-clockwise, the house's sign convention:
cte > 0 left of the centerline, he > 0 nose left, kappa > 0 where the road turns left). The
estimator outputs

    sa_est = (1 - lost(t)) sa_ideal(cte - ghost(t), he, kappa) + lost(t) drift + noise(t)
             + spike(t)

- ``noise``: an Ornstein-Uhlenbeck process (``tau_noise_s``), SD growing with intensity;
- ``lost`` (fog's failure, snow's too): the camera no longer sees the road ahead; a fraction
  ``lost`` of the command is replaced by a small steady ``drift`` (1..4 deg either way), so
  the car runs wide in a bend or drifts off a straight;
- ``ghost`` (snow and rain): the estimator follows a phantom lane edge (a snow bank, a
  reflection), i.e. steers as if the car were ``ghost`` metres off to one side; the phantom
  drifts away at 0.3..1.2 m/s to 4..9 m, so the car slides over toward a line parallel to the
  road (and back when the phantom is lost);
- ``spike`` (rain's): streaks on the lens; a steering offset of 6..18 deg for a fraction of a
  second.

Each failure starts at a hazard rate that grows with intensity above a weather-specific onset
(``hazard = h_max * clip((s - onset) / (1 - onset), 0, 1) ** 2``, s = intensity / 100) and
lasts an exponentially distributed time. Clear weather has noise only. Parameters were tuned
to the study's dataset statistics (docs/SIMULATOR.md, "The ADS world").

Randomness: one generator per car, seeded from (seed, run index), drawn in fixed blocks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion.scenario import Weather


@dataclass(frozen=True)
class WeatherEffect:
    """How one weather degrades the estimator (hazards in 1/s at full intensity)."""

    noise_sd_deg: tuple[float, float]  # at intensity 0 and 100 %
    onset: float  # intensity fraction below which no failure starts
    lost_hazard: float
    ghost_hazard: float
    spike_hazard: float


@dataclass(frozen=True)
class SteeringParams:
    """Knobs of the ideal lane keeper and of the error model."""

    wheelbase_m: float = 2.6
    k_cte: float = 1.2
    k_he: float = 1.0
    v_soft_mps: float = 1.0
    max_steer_deg: float = 25.0
    tau_noise_s: float = 0.5
    lost_fraction: tuple[float, float] = (0.6, 1.0)
    lost_drift_deg: tuple[float, float] = (1.0, 4.0)
    lost_mean_s: float = 4.0
    ghost_offset_m: tuple[float, float] = (4.0, 9.0)
    ghost_ramp_mps: tuple[float, float] = (0.3, 1.2)
    ghost_mean_s: float = 6.0
    spike_deg: tuple[float, float] = (6.0, 18.0)
    spike_mean_s: float = 0.6
    effects: dict[Weather, WeatherEffect] = field(
        default_factory=lambda: {
            Weather.CLEAR: WeatherEffect((1.5, 1.5), 1.0, 0.0, 0.0, 0.0),
            Weather.FOG: WeatherEffect((1.5, 3.0), 0.0, 1.0, 0.3, 0.0),
            Weather.RAIN: WeatherEffect((1.5, 3.5), 0.0, 0.2, 0.6, 1.0),
            Weather.SNOW: WeatherEffect((1.5, 3.5), 0.0, 0.5, 0.6, 0.0),
        }
    )
    perfect: bool = False  # sa_est = sa_ideal (tests)


def ideal_steer_rad(p: SteeringParams, cte_m, he_rad, curvature_1pm, speed_mps):
    """The ideal lane keeper's steering angle (rad, > 0 left), limited to +-max_steer."""
    lim = math.radians(p.max_steer_deg)
    cmd = (
        np.arctan(p.wheelbase_m * curvature_1pm)
        - p.k_he * he_rad
        - np.arctan(p.k_cte * cte_m / (np.maximum(speed_mps, 0.0) + p.v_soft_mps))
    )
    return np.clip(cmd, -lim, lim)


_N_U = 11  # uniforms per car per estimate: lost on/off/size/drift/side, ghost on/off/size/
# side/ramp, spike
_N_Z = 1  # normals: the OU noise


class SteeringEstimator:
    """Vectorised estimator for N cars with static (weather, intensity)."""

    def __init__(
        self,
        params: SteeringParams,
        weather: np.ndarray,
        intensity_pct: np.ndarray,
        seed: int,
        indices: np.ndarray,
        block: int = 256,
    ) -> None:
        self.p = params
        n = len(weather)
        self.n = n
        s = np.asarray(intensity_pct, float) / 100.0
        eff = [params.effects[Weather(int(w))] for w in weather]
        sd0 = np.array([e.noise_sd_deg[0] for e in eff])
        sd1 = np.array([e.noise_sd_deg[1] for e in eff])
        self.noise_sd_rad = np.radians(sd0 + (sd1 - sd0) * s)
        onset = np.array([e.onset for e in eff])
        ramp = np.clip((s - onset) / np.maximum(1.0 - onset, 1e-9), 0.0, 1.0) ** 2
        self.h_lost = np.array([e.lost_hazard for e in eff]) * ramp
        self.h_ghost = np.array([e.ghost_hazard for e in eff]) * ramp
        self.h_spike = np.array([e.spike_hazard for e in eff]) * ramp
        self._rngs = [
            np.random.Generator(
                np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(int(i), 7)))
            )
            for i in np.asarray(indices).ravel()
        ]
        self._block = block
        self._k = block
        self._u = np.empty((n, block, _N_U))
        self._z = np.empty((n, block, _N_Z))
        self.noise = np.zeros(n)
        self.lost = np.zeros(n)  # fraction of the command lost (0: nominal)
        self.drift_rad = np.zeros(n)
        self.ghost_m = np.zeros(n)  # phantom-lane offset now
        self.ghost_target_m = np.zeros(n)  # where it drifts to (0: nominal, drifting back)
        self.ghost_ramp_mps = np.ones(n)
        self.spike_rad = np.zeros(n)
        self.lost_count = np.zeros(n, np.int64)
        self.ghost_count = np.zeros(n, np.int64)
        self.spike_count = np.zeros(n, np.int64)

    def clear_failures(self, which: np.ndarray) -> None:
        """End every failure of the cars in ``which`` (they were put back on the road and
        see it afresh)."""
        for name in ("lost", "ghost_m", "ghost_target_m", "spike_rad"):
            setattr(self, name, np.where(which, 0.0, getattr(self, name)))

    def _draw(self) -> tuple[np.ndarray, np.ndarray]:
        if self._k == self._block:
            for j, rng in enumerate(self._rngs):
                self._u[j] = rng.random((self._block, _N_U))
                self._z[j] = rng.standard_normal((self._block, _N_Z))
            self._k = 0
        k = self._k
        self._k += 1
        return self._u[:, k, :], self._z[:, k, 0]

    def estimate(self, dt_s: float, cte_m, he_rad, curvature_1pm, speed_mps) -> np.ndarray:
        """Advance the error state by ``dt_s`` (the estimator's period) and return sa_est (rad)
        for every car."""
        p = self.p
        u, z = self._draw()
        # Ornstein-Uhlenbeck noise, exact discretisation.
        a = math.exp(-dt_s / p.tau_noise_s)
        self.noise = a * self.noise + math.sqrt(1.0 - a * a) * self.noise_sd_rad * z
        # Failure modes: start at their hazard, end at 1/mean duration (per estimate period).
        lost_on = (self.lost == 0.0) & (u[:, 0] < self.h_lost * dt_s)
        lost_off = (self.lost > 0.0) & (u[:, 1] < dt_s / p.lost_mean_s)
        size = p.lost_fraction[0] + (p.lost_fraction[1] - p.lost_fraction[0]) * u[:, 2]
        self.lost = np.where(lost_on, size, np.where(lost_off, 0.0, self.lost))
        lo, hi = p.lost_drift_deg
        drift = np.radians(lo + (hi - lo) * u[:, 8]) * np.where(u[:, 9] < 0.5, 1.0, -1.0)
        self.drift_rad = np.where(lost_on, drift, self.drift_rad)
        idle = (self.ghost_target_m == 0.0) & (self.ghost_m == 0.0)
        ghost_on = idle & (u[:, 3] < self.h_ghost * dt_s)
        ghost_off = (self.ghost_target_m != 0.0) & (u[:, 4] < dt_s / p.ghost_mean_s)
        g = p.ghost_offset_m[0] + (p.ghost_offset_m[1] - p.ghost_offset_m[0]) * u[:, 5]
        g = np.where(u[:, 6] < 0.5, g, -g)
        r0, r1 = p.ghost_ramp_mps
        self.ghost_ramp_mps = np.where(ghost_on, r0 + (r1 - r0) * u[:, 10], self.ghost_ramp_mps)
        self.ghost_target_m = np.where(ghost_on, g, np.where(ghost_off, 0.0, self.ghost_target_m))
        step = self.ghost_ramp_mps * dt_s
        self.ghost_m = self.ghost_m + np.clip(self.ghost_target_m - self.ghost_m, -step, step)
        spike_on = (self.spike_rad == 0.0) & (u[:, 7] < self.h_spike * dt_s)
        spike_off = (self.spike_rad != 0.0) & (u[:, 7] < dt_s / p.spike_mean_s)
        mag = np.radians(p.spike_deg[0] + (p.spike_deg[1] - p.spike_deg[0]) * u[:, 2])
        sgn = np.where(u[:, 6] < 0.5, 1.0, -1.0)
        self.spike_rad = np.where(spike_on, sgn * mag, np.where(spike_off, 0.0, self.spike_rad))
        self.lost_count += lost_on
        self.ghost_count += ghost_on
        self.spike_count += spike_on
        ideal = ideal_steer_rad(p, cte_m, he_rad, curvature_1pm, speed_mps)
        if p.perfect:
            return ideal
        seen = ideal_steer_rad(
            p, np.asarray(cte_m) - self.ghost_m, he_rad, curvature_1pm, speed_mps
        )
        lim = math.radians(p.max_steer_deg)
        out = seen * (1.0 - self.lost) + self.lost * self.drift_rad + self.noise + self.spike_rad
        return np.clip(out, -lim, lim)
