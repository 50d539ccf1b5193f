"""One requirement's forecasting: model spec check, window, forecaster call, Forecast.

The monitor treats a forecaster as untrusted code: a spec that does not fit the live inputs
disables the requirement (SCHEMA_MISMATCH) instead of guessing; an exception, a wrong shape or a
NaN becomes FORECASTER_ERROR; compute time over the deadline is counted (FORECASTER_DEADLINE).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from companion.adaptation import QuantileTracker
from companion.config import MonitorConfig
from companion.decisions import Forecast, NoForecastReason, Requirement
from companion.policy import RequirementPolicy
from companion.scenario import Scenario
from companion.windows import (
    PAST_REAL_COLUMNS,
    STATIC_CAT_NAMES,
    STATIC_REAL_NAMES,
    TARGET_COLUMNS,
    History,
)
from models.api import Forecaster

_CARDINALITY = {"period": 3, "cloud": 4, "weather": 4}
# Estimator outputs a kind of estimator does not produce (their history column holds 0); a
# derived input is refused when one of its sources is among them.
_NOT_FROM = {"steering": {"cte_est_m", "he_est_deg"}, "cte_he": {"sa_est_deg"}}


def _estimator_inputs(name: str) -> set[str]:
    """Raw estimator columns a past input reads (itself, or a derived input's sources)."""
    col = PAST_REAL_COLUMNS.get(name)
    if isinstance(col, tuple):
        from models.api import DERIVED_PAST_REAL

        return {name, *DERIVED_PAST_REAL[name]}
    return {name}


def estimator_kind(cfg: MonitorConfig) -> str:
    """ "steering" for a steering-angle estimator (the lane-keeping ADS), else "cte_he"."""
    return "steering" if cfg.mavlink.estimator_mapping().steer_name else "cte_he"


def check_spec(
    req: Requirement, forecaster: Forecaster, q: float, estimator: str = "cte_he"
) -> str | None:
    """Why ``forecaster`` cannot serve ``req`` with the live inputs (None: it can).
    ``estimator``: "cte_he" (a TinyTaxiNet-like estimator) or "steering" (a steering angle)."""
    spec = forecaster.spec
    sch = spec.schema
    if sch.target != req.target:
        return f"target {sch.target!r} != {req.target!r}"
    bad = [n for n in sch.past_real if n not in PAST_REAL_COLUMNS]
    if bad:
        return f"past_real {bad} not in {sorted(PAST_REAL_COLUMNS)}"
    missing = [n for n in sch.past_real if _estimator_inputs(n) & _NOT_FROM[estimator]]
    if missing:
        return f"past_real {missing} not produced by a {estimator} estimator"
    for name, card in zip(sch.static_cat, sch.static_cat_cardinality, strict=False):
        if name not in STATIC_CAT_NAMES or _CARDINALITY[name] != card:
            return f"static_cat {name!r} (cardinality {card}) unknown"
    bad = [n for n in sch.static_real if n not in STATIC_REAL_NAMES]
    if bad:
        return f"static_real {bad} not in {list(STATIC_REAL_NAMES)}"
    if not any(abs(level - q) < 1e-9 for level in spec.quantiles):
        return f"quantile {q} not in model quantiles {list(spec.quantiles)}"
    if not (spec.horizon >= 1 and spec.context_length >= 1 and spec.dt_s > 0):
        return f"bad spec horizon={spec.horizon} k={spec.context_length} dt={spec.dt_s}"
    return None


class RequirementSlot:
    """Per-requirement wiring: forecaster, its input columns, static arrays, policy, counters.

    ``mismatch`` says why the forecaster was refused (None: in use)."""

    def __init__(self, req: Requirement, cfg: MonitorConfig, f: Forecaster):
        self.req = req
        self.threshold = cfg.requirement(req).threshold
        pcfg = cfg.policy_for(req)  # the requirement's own decision quantile and policy
        why = check_spec(req, f, pcfg.quantile, estimator_kind(cfg))
        self.forecaster = f if why is None else None
        self.mismatch = why
        acts = cfg.action.acts and cfg.requirement(req).intervene  # per-requirement action
        self.policy = RequirementPolicy(req, pcfg, acts)
        self.q = pcfg.quantile
        self.deadline_ns = int(cfg.health.forecaster_deadline_ms * 1e6)
        self.deadline_misses = 0
        self.last_miss_ns: int | None = None
        self.last_error_ns: int | None = None
        self.tracker: QuantileTracker | None = None  # the decision threshold's adaptation
        if self.forecaster is not None:
            spec = f.spec
            sch = spec.schema
            self.k = spec.context_length
            self.dt = spec.dt_s
            self.levels = tuple(spec.quantiles)
            self.qi = next(i for i, lv in enumerate(self.levels) if abs(lv - pcfg.quantile) < 1e-9)
            self.target_col = TARGET_COLUMNS[sch.target]
            self.past_cols = tuple(PAST_REAL_COLUMNS[n] for n in sch.past_real)
            self.cat_names = sch.static_cat
            self.real_names = sch.static_real
            self.static_cat = np.zeros(len(sch.static_cat), dtype=np.int64)
            self.static_real = np.zeros(len(sch.static_real), dtype=np.float64)
            self.tracker = QuantileTracker(
                spec.horizon, spec.dt_s, pcfg.quantile, pcfg.adapt_step, pcfg.adapt_bound
            )

    def set_static(self, sc: Scenario, weather: int = 0, intensity_pct: float = 0.0) -> None:
        """Fill the static covariates of a new run (schema units: codes, m, deg, %); the ADS's
        weather and intensity come from the config (or the runtime override)."""
        if self.forecaster is None:
            return
        values = {
            "period": int(sc.period),
            "cloud": int(sc.cloud),
            "start_cte_m": sc.start_cte_m,
            "start_he_deg": math.degrees(sc.start_he_rad),
            "weather": int(weather),
            "intensity_pct": float(intensity_pct),
        }
        for i, n in enumerate(self.cat_names):
            self.static_cat[i] = values[n]
        for i, n in enumerate(self.real_names):
            self.static_real[i] = values[n]

    def run(
        self, history: History, t: int, clock_ns: Callable[[], int]
    ) -> tuple[Forecast | None, NoForecastReason | None]:
        """Forecast at cycle time ``t`` (ns) from ``history``; ``clock_ns`` times the model."""
        if self.forecaster is None:
            return None, NoForecastReason.DISABLED
        w = history.window(
            t, self.k, self.dt, self.target_col, self.past_cols, self.static_cat, self.static_real
        )
        if w is None:
            return None, NoForecastReason.WARMING_UP
        t0 = clock_ns()
        try:
            q = np.asarray(self.forecaster.predict(w), dtype=np.float64)
        except Exception:  # an untrusted model must not take the monitor down; health says so
            self.last_error_ns = t
            return None, NoForecastReason.FORECASTER_ERROR
        latency = clock_ns() - t0
        if latency > self.deadline_ns:
            self.deadline_misses += 1
            self.last_miss_ns = t
        if (
            q.ndim != 2
            or q.shape[1] != len(self.levels)
            or q.shape[0] < 1
            or not np.isfinite(q).all()
        ):
            self.last_error_ns = t
            return None, NoForecastReason.FORECASTER_ERROR
        tail = self.tracker.adapt(q[:, self.qi])
        self.tracker.issued(t, tail)
        fc = Forecast.from_tail(self.req, t, self.dt, self.levels, q, self.q, tail, latency)
        return fc, None
