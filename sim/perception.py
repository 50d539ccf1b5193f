"""Perception-error model: the stand-in for TinyTaxiNet's (cte, he) estimates.

The estimate of vehicle i at time t is

    cte_est = cte_act + s_cte * (bias_cte + e_cte(t)) - lock_offset(t)
    he_est  = he_act  + s_he  * (bias_he  + e_he(t))  + burst(t)

- ``e = (e_cte, e_he)`` is the *nominal* error: the sum of a slow and a fast Ornstein-Uhlenbeck
  process (time constants ``tau_slow_s``, ``tau_fast_s``), advanced at every integration step
  with the exact OU discretisation, so consecutive frames look alike whatever the frame rate.
  Both components have the stationary covariance ``[[sd_cte^2, r sd_cte sd_he], [., sd_he^2]]``
  split ``slow_fraction`` / ``1 - slow_fraction`` in variance, so the total matches the
  morning clear-sky calibration (SD 1.5 m, 3.1 deg, corr -0.6, bias +0.14 m, +1.0 deg).
- ``s_cte``, ``s_he`` are the scenario degradation factors (period of day x cloud cover; see
  :func:`degradation`).
- ``lock_offset``: the dominant cte failure. At a scenario-dependent hazard rate the estimator
  locks onto a line parallel to the centerline, ``D`` metres away (|D| > 5 m), and reports the
  cross-track error relative to that line; the controller then follows it. The offset ramps to
  D at a finite rate (the estimate slides over, it does not teleport) and is released at a
  (smaller) hazard rate, ramping back to 0.
- ``burst``: heading-error bursts: at a hazard rate, a heading offset of 6..16 deg for an
  exponentially distributed duration.

Randomness comes from a :class:`NoiseSource`: one numpy Generator per vehicle (seeded from
``(seed, vehicle_index)``), drawn in fixed blocks, so a vehicle's trajectory does not depend on
how many other vehicles are simulated beside it.

Parameters were tuned as described in docs/SIMULATOR.md ("Calibration").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# Channels of the per-step noise block (see NoiseSource).
N_NORMAL = 4  # slow OU (2), fast OU (2)
# lock on, lock off, lock side, lock size, lock ramp, burst on, burst size/sign, burst end
N_UNIFORM = 8
N_STATIC = 4  # per-episode constants: taxi distance jitter, 3 spare


@dataclass(frozen=True)
class PerceptionParams:
    """All knobs of the error model. SI units except where the name says ``_deg``."""

    sd_cte_m: float = 1.5
    sd_he_deg: float = 3.1
    corr: float = -0.6
    bias_cte_m: float = 0.14
    bias_he_deg: float = 1.0
    tau_slow_s: float = 30.0
    tau_fast_s: float = 0.4
    tau_smooth_s: float = 4.0  # low-pass on the slow component: smooth, differentiable drift
    slow_fraction: float = 0.92
    # Degradation (multiplies the nominal error SD and bias), by period then cloud code.
    period_scale_cte: tuple[float, float, float] = (1.0, 1.25, 2.6)
    period_scale_he: tuple[float, float, float] = (1.0, 1.15, 1.6)
    cloud_scale: tuple[tuple[float, float, float, float], ...] = (
        (1.0, 1.05, 1.12, 1.2),  # morning
        (1.0, 1.08, 1.3, 1.4),  # afternoon: moderate/high cloud the hardest daytime case
        (1.0, 1.02, 1.05, 1.08),  # night: already dark, cloud matters less
    )
    # Lock-on-parallel-line failure: hazard (1/s) by period, multiplied by the cloud factor.
    lock_hazard_per_s: tuple[float, float, float] = (0.0020, 0.0050, 0.0160)
    lock_cloud_factor: tuple[float, float, float, float] = (1.0, 1.2, 1.6, 2.0)
    lock_release_per_s: float = 1.0 / 150.0
    lock_offset_m: tuple[float, float] = (5.5, 9.0)
    lock_ramp_mps: tuple[float, float] = (0.1, 0.35)
    lock_same_side_p: float = 0.7  # locks tend to grab the line on the side the aircraft is on
    # Heading-error bursts.
    burst_hazard_per_s: tuple[float, float, float] = (0.0008, 0.0015, 0.0025)
    burst_cloud_factor: tuple[float, float, float, float] = (1.0, 1.1, 1.3, 1.5)
    burst_deg: tuple[float, float] = (6.0, 16.0)
    burst_mean_s: float = 4.0
    enable_failures: bool = True
    perfect: bool = False  # estimator returns the true state (tests, baselines)


def degradation(
    params: PerceptionParams, period: np.ndarray, cloud: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Error SD multipliers (s_cte, s_he) per vehicle; shape (N,) each."""
    period = np.asarray(period, dtype=np.int64)
    cloud = np.asarray(cloud, dtype=np.int64)
    cs = np.asarray(params.cloud_scale)[period, cloud]
    s_cte = np.asarray(params.period_scale_cte)[period] * cs
    s_he = np.asarray(params.period_scale_he)[period] * cs
    return s_cte, s_he


def hazards(
    params: PerceptionParams, period: np.ndarray, cloud: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(lock onset, heading burst) hazard rates in 1/s per vehicle; shape (N,) each."""
    period = np.asarray(period, dtype=np.int64)
    cloud = np.asarray(cloud, dtype=np.int64)
    lock = (
        np.asarray(params.lock_hazard_per_s)[period] * np.asarray(params.lock_cloud_factor)[cloud]
    )
    burst = (
        np.asarray(params.burst_hazard_per_s)[period] * np.asarray(params.burst_cloud_factor)[cloud]
    )
    return lock, burst


class NoiseSource:
    """Per-vehicle random streams, drawn in blocks of ``block`` steps.

    ``static_uniform`` (N, N_STATIC) holds per-episode uniforms drawn first. ``next()`` returns ``(normal (N, N_NORMAL), uniform (N, N_UNIFORM))`` for one step. Vehicle i
    draws from ``Generator(PCG64(SeedSequence(seed, spawn_key=(index_i,))))`` only.
    """

    def __init__(self, seed: int, indices: np.ndarray, block: int = 200) -> None:
        self._rngs = [
            np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(int(i),))))
            for i in np.asarray(indices).ravel()
        ]
        # Per-episode constants first (N_STATIC uniforms), then the per-step blocks.
        self.static_uniform = np.stack([rng.random(N_STATIC) for rng in self._rngs])
        self._block = block
        self._k = block
        self._z = np.empty((len(self._rngs), block, N_NORMAL))
        self._u = np.empty((len(self._rngs), block, N_UNIFORM))

    def next(self) -> tuple[np.ndarray, np.ndarray]:
        if self._k == self._block:
            for j, rng in enumerate(self._rngs):
                self._z[j] = rng.standard_normal((self._block, N_NORMAL))
                self._u[j] = rng.random((self._block, N_UNIFORM))
            self._k = 0
        k = self._k
        self._k += 1
        return self._z[:, k, :], self._u[:, k, :]


@dataclass
class PerceptionState:
    """Mutable per-vehicle state of the error model (arrays of shape (N,) or (N, 2))."""

    ou_slow: np.ndarray
    ou_fast: np.ndarray
    slow_smooth: np.ndarray
    lock_target_m: np.ndarray
    lock_offset_m: np.ndarray
    lock_ramp_mps: np.ndarray
    burst_rad: np.ndarray
    locked: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    lock_count: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    burst_count: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


class PerceptionModel:
    """Vectorised error model over N vehicles. Call :meth:`advance` once per integration step,
    :meth:`estimate` whenever the estimator produces an output (the control tick)."""

    def __init__(
        self,
        params: PerceptionParams,
        period: np.ndarray,
        cloud: np.ndarray,
        noise: NoiseSource,
    ) -> None:
        n = len(np.asarray(period))
        self.params = params
        self._noise = noise
        self.s_cte, self.s_he = degradation(params, period, cloud)
        self.lock_hazard, self.burst_hazard = hazards(params, period, cloud)
        # Cholesky factor of the unit-variance correlation matrix [[1, r], [r, 1]].
        r = params.corr
        self._chol = np.array([[1.0, 0.0], [r, math.sqrt(1.0 - r * r)]])
        self._sd = np.array([params.sd_cte_m, math.radians(params.sd_he_deg)])
        self._bias = np.array([params.bias_cte_m, math.radians(params.bias_he_deg)])
        self.state = PerceptionState(
            ou_slow=np.zeros((n, 2)),
            ou_fast=np.zeros((n, 2)),
            slow_smooth=np.zeros((n, 2)),
            lock_target_m=np.zeros(n),
            lock_offset_m=np.zeros(n),
            lock_ramp_mps=np.zeros(n),
            burst_rad=np.zeros(n),
            locked=np.zeros(n, bool),
            lock_count=np.zeros(n, np.int64),
            burst_count=np.zeros(n, np.int64),
        )
        self._started = False

    def advance(self, dt_s: float, cte_act_m: np.ndarray, active: np.ndarray) -> None:
        """Advance the error processes by ``dt_s`` for vehicles where ``active`` (bool (N,))."""
        z, u = self._noise.next()
        st, p = self.state, self.params
        if not self._started:
            # Start the OU processes from their stationary distribution (first step only).
            st.ou_slow[:] = z[:, 0:2]
            st.ou_fast[:] = z[:, 2:4]
            st.slow_smooth[:] = st.ou_slow
            self._started = True
            return
        a_s = math.exp(-dt_s / p.tau_slow_s)
        a_f = math.exp(-dt_s / p.tau_fast_s)
        act = active[:, None]
        st.ou_slow[:] = np.where(
            act, a_s * st.ou_slow + math.sqrt(1 - a_s * a_s) * z[:, 0:2], st.ou_slow
        )
        st.ou_fast[:] = np.where(
            act, a_f * st.ou_fast + math.sqrt(1 - a_f * a_f) * z[:, 2:4], st.ou_fast
        )
        b = math.exp(-dt_s / p.tau_smooth_s)
        st.slow_smooth[:] = np.where(act, b * st.slow_smooth + (1 - b) * st.ou_slow, st.slow_smooth)
        if not p.enable_failures:
            return
        # Lock onset / release (Bernoulli per step with p = hazard * dt).
        onset = active & ~st.locked & (u[:, 0] < self.lock_hazard * dt_s)
        release = active & st.locked & (u[:, 1] < p.lock_release_per_s * dt_s)
        if onset.any():
            side_cur = np.where(cte_act_m >= 0.0, 1.0, -1.0)
            side = np.where(u[:, 2] < p.lock_same_side_p, side_cur, -side_cur)
            lo, hi = p.lock_offset_m
            size = lo + (hi - lo) * u[:, 3]
            rlo, rhi = p.lock_ramp_mps
            st.lock_target_m[:] = np.where(onset, side * size, st.lock_target_m)
            st.lock_ramp_mps[:] = np.where(onset, rlo + (rhi - rlo) * u[:, 4], st.lock_ramp_mps)
            st.locked |= onset
            st.lock_count += onset
        if release.any():
            st.lock_target_m[:] = np.where(release, 0.0, st.lock_target_m)
            st.locked &= ~release
        step = st.lock_ramp_mps * dt_s
        delta = np.clip(st.lock_target_m - st.lock_offset_m, -step, step)
        st.lock_offset_m += np.where(active, delta, 0.0)
        # Heading bursts.
        in_burst = st.burst_rad != 0.0
        b_on = active & ~in_burst & (u[:, 5] < self.burst_hazard * dt_s)
        b_off = active & in_burst & (u[:, 7] < dt_s / p.burst_mean_s)
        if b_on.any():
            lo, hi = p.burst_deg
            v = 2.0 * u[:, 6] - 1.0  # sign and size from one uniform
            mag = np.radians(lo + (hi - lo) * np.abs(v))
            st.burst_rad[:] = np.where(b_on, np.copysign(mag, v), st.burst_rad)
            st.burst_count += b_on
        st.burst_rad[:] = np.where(b_off, 0.0, st.burst_rad)

    def nominal_error(self, fast: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Current nominal errors (cte m, he rad) without failures; shape (N,) each. With
        ``fast`` False the slow part alone (bias included): what persists beyond a second,
        which an observer of the estimator's outputs can only estimate (bench/gate_frontier.py)."""
        p = self.params
        # A low-passed OU (tau1, then tau2) has variance tau1 / (tau1 + tau2): renormalise.
        w_s = math.sqrt(p.slow_fraction * (p.tau_slow_s + p.tau_smooth_s) / p.tau_slow_s)
        w_f = math.sqrt(1.0 - p.slow_fraction) if fast else 0.0
        z = w_s * self.state.slow_smooth + w_f * self.state.ou_fast  # unit variance, independent
        e = (z @ self._chol.T) * self._sd + self._bias
        return self.s_cte * e[:, 0], self.s_he * e[:, 1]

    def estimate(
        self, cte_act_m: np.ndarray, he_act_rad: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(cte_est_m, he_est_rad) for the current true state; shape (N,) each."""
        if self.params.perfect:
            return np.array(cte_act_m, dtype=float), np.array(he_act_rad, dtype=float)
        e_c, e_h = self.nominal_error()
        st = self.state
        return cte_act_m + e_c - st.lock_offset_m, he_act_rad + e_h + st.burst_rad
