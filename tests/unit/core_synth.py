"""Test helpers for the monitor core: a tiny Forecaster and a deterministic synthetic taxi run.

Not a test module (no ``test_`` prefix): imported by tests/unit/test_core_*.py and friends.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from geometry import KMWH_04
from mavlink_io.samples import Attitude, EstimatorOutput, PositionFix, SystemTime
from models.api import QUANTILES, FeatureSchema, ForecastSpec, Window, WindowBatch

_Z = np.array([-2.5758, -1.96, -1.6449, 0.0, 1.6449, 1.96, 2.5758])
UTC_MORNING_US = 1_718_990_000_000_000  # 2024-06-21 17:13 UTC: 09:16 local solar time at KMWH


class FakeForecaster:
    """Satisfies models.api.Forecaster: the median continues the last one-step trend of y, the
    band is +- sigma * sqrt(lead) Gaussian quantiles. Records every window it saw."""

    def __init__(
        self, target: str, sigma: float = 0.2, horizon: int = 3, cm: int = 3, past_real=None
    ):
        schema = FeatureSchema.for_target(target)
        if past_real is not None:
            schema = dataclasses.replace(schema, past_real=tuple(past_real))
        self.spec = ForecastSpec("fake", target, horizon, cm, 1.0, QUANTILES, schema)
        self.sigma = sigma
        self.windows: list[Window] = []
        self._steps = np.arange(1, horizon + 1, dtype=float)[:, None]

    def predict(self, window: Window) -> np.ndarray:
        self.windows.append(window)
        y = window.y_past
        slope = y[-1] - y[-2]
        return y[-1] + slope * self._steps + self.sigma * np.sqrt(self._steps) * _Z[None, :]

    def predict_batch(self, batch: WindowBatch) -> np.ndarray:
        return np.stack(
            [self.predict(Window(*[f[i] for f in batch])) for i in range(len(batch.y_past))]
        )


@functools.cache
def taxi_run(
    duration_s: float = 40.0,
    hz: int = 10,
    speed_mps: float = 5.0,
    drift_start_s: float | None = 20.0,
    drift_mps: float = 0.5,
    est_noise_m: float = 0.3,
    seed: int = 0,
    utc_us: int | None = UTC_MORNING_US,
    dropout: tuple[float, float] | None = None,
    glitch_at_s: tuple[float, ...] = (),
    glitch_m: float = 40.0,
    nan_estimates_at_s: tuple[float, ...] = (),
    estimator_silent: tuple[float, float] | None = None,
    est_every: int = 1,
    he_drift_degps: float = 0.0,
    he_drift_start_s: float = 20.0,
):
    """Samples of one run down KMWH 04 in time order: PositionFix + Attitude + EstimatorOutput
    at ``hz`` and SystemTime at 1 Hz. cte drifts left at ``drift_mps`` from ``drift_start_s``
    (violation, |cte| >= 5 m, at drift_start + 5/drift_mps). Faults: a position ``dropout``
    (start, end) s, GPS ``glitch_at_s`` (fixes moved ``glitch_m`` sideways), NaN estimates,
    an estimator silence window. The estimator publishes every ``est_every``-th tick (the
    emulator's 1 s control period is ``est_every=hz``)."""
    rng = np.random.default_rng(seed)
    rw = KMWH_04
    s, c = math.sin(rw.heading_rad), math.cos(rw.heading_rad)
    out = []
    n = int(round(duration_s * hz))
    for i in range(n):
        t = i / hz
        tn = i * 10**9 // hz
        along = 100.0 + speed_mps * t
        drifting = drift_start_s is not None and t >= drift_start_s
        cte = drift_mps * (t - drift_start_s) if drifting else 0.0
        vlat = drift_mps if drifting else 0.0
        # Heading error (nose left > 0) grows from he_drift_start_s; the estimator sees it too.
        he = math.radians(he_drift_degps * max(0.0, t - he_drift_start_s))
        if utc_us is not None and i % hz == 0:
            out.append(SystemTime(tn, utc_us + tn // 1000))
        in_dropout = dropout is not None and dropout[0] <= t < dropout[1]
        if not in_dropout:
            glitch = any(abs(t - g) < 0.5 / hz for g in glitch_at_s)
            lat, lon = rw.from_runway(along, cte + (glitch_m if glitch else 0.0))
            ve = speed_mps * s - c * vlat
            vn = speed_mps * c + s * vlat
            out.append(PositionFix(tn, float(lat), float(lon), 360.0, vn, ve, None, tn // 10**6))
            yaw = rw.heading_from_error(he)
            out.append(Attitude(tn + 1000, 0.0, 0.0, float(yaw), 0.0, tn // 10**6))
        silent = estimator_silent is not None and estimator_silent[0] <= t < estimator_silent[1]
        noise = float(rng.normal(0.0, est_noise_m))
        if not silent and i % est_every == 0:
            if any(abs(t - x) < 0.5 / hz for x in nan_estimates_at_s):
                out.append(EstimatorOutput(tn + 2000, math.nan, he))
            else:
                out.append(EstimatorOutput(tn + 2000, cte + noise, he))
    return tuple(out)


def violation_time_s(
    drift_start_s: float = 20.0, drift_mps: float = 0.5, thr: float = 5.0
) -> float:
    return drift_start_s + thr / drift_mps
