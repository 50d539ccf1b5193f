"""A trend-extrapolating analytic forecaster for plumbing tests ONLY; never the product's model.

It satisfies ``models.api.Forecaster`` so the live app, the demo tests and the benchmarks can run
before (or without) trained artifacts. The median continues the recent linear trend of the
safety metric; the other quantiles spread with the residual scale of that fit and sqrt(lead).
The product loads its forecasters with ``models.load``; this class is chosen only by tests or by
an explicit ``--model analytic`` style flag that says so in its output.
"""

from __future__ import annotations

import math

import numpy as np

from models.api import QUANTILES, FeatureSchema, ForecastSpec, Window, WindowBatch

# Standard-normal quantiles of QUANTILES, precomputed so predict() allocates little.
_Z = {
    0.005: -2.5758,
    0.025: -1.9600,
    0.05: -1.6449,
    0.5: 0.0,
    0.95: 1.6449,
    0.975: 1.9600,
    0.995: 2.5758,
}


class TrendForecaster:
    """Linear-trend forecaster of the safety metric with Gaussian quantile bands.

    ``target`` is ``cte`` (metric in m) or ``he`` (metric in deg). ``min_sigma`` (target units)
    keeps the band from collapsing on perfectly smooth series.
    """

    def __init__(
        self,
        target: str,
        horizon: int = 3,
        context_multiplier: int = 3,
        dt_s: float = 1.0,
        min_sigma: float = 0.15,
        schema: FeatureSchema | None = None,
    ) -> None:
        self.spec = ForecastSpec(
            kind="analytic-trend",
            target=target,
            horizon=horizon,
            context_multiplier=context_multiplier,
            dt_s=dt_s,
            quantiles=QUANTILES,
            schema=schema or FeatureSchema.for_target(target),
        )
        self._min_sigma = float(min_sigma)
        self._z = np.array([_Z[q] for q in QUANTILES])
        self._lead = np.arange(1, horizon + 1, dtype=float)

    def predict(self, window: Window) -> np.ndarray:
        """Window -> quantiles, shape (h, Q), target units."""
        y = np.asarray(window.y_past, dtype=float)
        y = y[np.isfinite(y)]
        h = self.spec.horizon
        if y.size == 0:
            return np.zeros((h, len(QUANTILES)))
        if y.size == 1:
            slope, last, sigma = 0.0, float(y[-1]), self._min_sigma
        else:
            x = np.arange(y.size, dtype=float)
            slope, icpt = np.polyfit(x, y, 1)
            resid = y - (slope * x + icpt)
            last = float(slope * x[-1] + icpt)
            sigma = max(self._min_sigma, float(np.std(resid)) * math.sqrt(2.0))
        median = last + slope * self._lead
        spread = sigma * np.sqrt(self._lead)
        return median[:, None] + spread[:, None] * self._z[None, :]

    def predict_batch(self, batch: WindowBatch) -> np.ndarray:
        """Batch -> quantiles, shape (B, h, Q)."""
        return np.stack(
            [
                self.predict(
                    Window(
                        batch.y_past[i],
                        batch.past_real[i],
                        batch.static_cat[i],
                        batch.static_real[i],
                    )
                )
                for i in range(batch.y_past.shape[0])
            ]
        )


def trend_forecasters(horizon: int = 3, context_multiplier: int = 3) -> dict[str, TrendForecaster]:
    """Both requirements' test forecasters keyed by requirement name (``cte``, ``he``)."""
    return {
        "cte": TrendForecaster("cte", horizon, context_multiplier),
        "he": TrendForecaster("he", horizon, context_multiplier, min_sigma=0.3),
    }
