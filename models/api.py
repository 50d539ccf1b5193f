"""The one forecaster interface shared by all four models, the monitor and replay.

A forecaster maps one window of history to quantiles of the safety metric over the next ``h``
steps. Windows carry values in the units named by the feature schema (``FeatureSchema``); the
model artifact stores the schema it was trained with and loading checks it against the caller's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

QUANTILES: tuple[float, ...] = (0.005, 0.025, 0.05, 0.5, 0.95, 0.975, 0.995)


def toward_edge(value, cte_m):
    """``value`` oriented toward the nearer runway edge: ``value * sign(cte)`` (cte > 0 left of
    the centerline, he > 0 nose left). For the fused heading error: > 0 while the aircraft
    closes on the edge it is nearest, < 0 while it heads back (at 5 m/s, +3 deg is 0.26 m/s
    toward the edge); for the estimator's cte: > 0 when the estimate puts the aircraft on its
    true side, so the controller steers it back. Floats and arrays; 0 on the centerline.

    The same maths orients by the fused heading error instead (``value * sign(he)``): then
    ``value`` is seen from the heading limit the nose is nearer (the he model's inputs)."""
    return value * np.sign(cte_m)


# Past inputs derived from other columns: name -> (value column, orienting column); the input
# is ``toward_edge(value, orienting)`` row by row. The model then sees every signed input in
# the frame of the limit it is nearest, which the unsigned target (|cte| - 5 or |he| - 5)
# alone does not give it:
# - oriented by the fused cte (``*_out_*``, the cte model): toward the nearer runway edge;
# - oriented by the fused he (``*_hdg_*``, the he model): toward the heading limit the nose is
#   nearer; e.g. ``he_est_hdg_deg`` > |he| means the estimate over-reads the heading, so the
#   controller steers the nose back across the centerline (docs/RESULTS.md, "The he model").
# The monitor computes the same from its fused state (companion/windows.py).
DERIVED_PAST_REAL: dict[str, tuple[str, str]] = {
    "he_out_deg": ("he_act_deg", "cte_act_m"),
    "cte_est_out_m": ("cte_est_m", "cte_act_m"),
    "he_est_out_deg": ("he_est_deg", "cte_act_m"),
    "he_est_hdg_deg": ("he_est_deg", "he_act_deg"),
    "cte_est_hdg_m": ("cte_est_m", "he_act_deg"),
    "cte_hdg_m": ("cte_act_m", "he_act_deg"),
}


@dataclass(frozen=True)
class FeatureSchema:
    """Names (with units) and order of every model input.

    Default for requirement ``cte``: target ``y_cte_m``; for ``he``: ``y_he_deg``. ``past_real``
    names dataset columns or ``DERIVED_PAST_REAL`` inputs (e.g. ``he_out_deg``).
    """

    target: str
    past_real: tuple[str, ...] = ("cte_est_m", "he_est_deg")
    static_cat: tuple[str, ...] = ("period", "cloud")
    static_cat_cardinality: tuple[int, ...] = (3, 4)
    static_real: tuple[str, ...] = ("start_cte_m", "start_he_deg")

    @classmethod
    def for_target(cls, target: str) -> FeatureSchema:
        """``target`` is the requirement name, ``cte`` or ``he``."""
        names = {"cte": "y_cte_m", "he": "y_he_deg"}
        if target not in names:
            raise ValueError(f"target: expected one of {sorted(names)}, found {target!r}")
        return cls(target=names[target])


class Window(NamedTuple):
    """One forecasting input, unnormalised, in schema units.

    - ``y_past``: shape (k,), the safety metric at t-k+1..t.
    - ``past_real``: shape (k, len(schema.past_real)), the past inputs (by default the estimator
      outputs) at the same steps.
    - ``static_cat``: shape (len(schema.static_cat),), int64 category codes.
    - ``static_real``: shape (len(schema.static_real),).
    """

    y_past: np.ndarray
    past_real: np.ndarray
    static_cat: np.ndarray
    static_real: np.ndarray


class WindowBatch(NamedTuple):
    """A batch of windows: the same fields as :class:`Window` with a leading batch axis (B, ...)."""

    y_past: np.ndarray
    past_real: np.ndarray
    static_cat: np.ndarray
    static_real: np.ndarray


@dataclass(frozen=True)
class ForecastSpec:
    """What a forecaster needs and produces. ``context_length`` k = cm * h steps of ``dt_s``."""

    kind: str
    target: str
    horizon: int
    context_multiplier: int
    dt_s: float
    quantiles: tuple[float, ...]
    schema: FeatureSchema

    @property
    def context_length(self) -> int:
        return self.horizon * self.context_multiplier


class Forecaster(Protocol):
    """Anything that forecasts quantiles of the safety metric.

    ``predict`` returns shape (h, Q) in target units, quantiles non-decreasing along Q, ordered
    as ``spec.quantiles``; ``predict_batch`` returns shape (B, h, Q).
    """

    spec: ForecastSpec

    def predict(self, window: Window) -> np.ndarray: ...

    def predict_batch(self, batch: WindowBatch) -> np.ndarray: ...
