"""Evaluation on the test part (rolling windows): q-Risk, violation prediction, baselines.

``evaluate(forecaster, dataset) -> EvalReport``; ``EvalReport.to_json()`` is exactly the object
``companion evaluate --json`` prints:

    {"model": {...}, "data": {...}, "n_windows": N, "alarm_quantile": 0.995,
     "q_risk": {"0.005": .., ..., "0.995": ..},
     "violation": {"0.5": {tp, fp, fn, tn, precision, recall, f3, lead_time_s, ...}, ...},
     "lead_time_s": <lead time at alarm_quantile>,
     "baselines": {"reactive": {..., "margin": m}, "persistence": {...}},
     "y_noise_std": 0.0,
     "reactive_lead_matched": {...},
     "events": {"0.995": {warnings, share_followed_by_violation, warnings_per_nominal_hour,
                          median_warning_duration_s, ...}, ..., "reactive": {...}}}

A violation is predicted for a window when the maximum over the horizon of a quantile is >= 0
and is true when the maximum of the actual metric over the horizon is >= 0. The reactive
baseline alarms when the current metric is >= -margin, the margin (target units) maximising F3
on the validation part; persistence forecasts the current value for every step and quantile.
``reactive_lead_matched`` is the reactive monitor at the smallest margin whose lead time is at
least the forecaster's (at ``alarm_quantile``), for an F3 comparison at an equal lead time.

``coverage``: the empirical coverage per quantile level (share of (window, step) with
y <= the forecast quantile): ``{"raw": {...}, "raw_ci95": {...}}`` (the interval from
resampling whole test episodes: how precisely this test set measures it), and for a calibrated
forecaster (models/calibration.py) also ``"calibrated"`` and ``"calibrated_ci95"``, with
``calibration`` (its data's description) and ``violation_raw`` (the violation metrics before calibration; ``violation`` is always the
forecaster as given, i.e. calibrated).

``events``: the same alarms as a pilot would see them (models/alarm_events.py): per episode's
test part, a warning is a run of consecutive alarmed windows (no debounce, no cooldown: the raw
forecaster, not the monitor's policy), a nominal test part one without a violation of either
requirement (the dataset carries both metrics).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from models.alarm_events import Timeline, alarm_event_metrics, intervals
from models.api import Forecaster
from models.calibration import CalibratedForecaster, coverage, coverage_ci95
from models.metrics import ViolationMetrics, q_risk, violation_metrics
from models.windowing import Part, WindowArrays, make_windows

ALARM_QUANTILE = 0.995
MARGIN_GRID = np.round(np.arange(0.0, 5.0001, 0.05), 4)  # target units (m or deg)


def qkey(q: float) -> str:
    """Quantile key as written in JSON: 0.995 -> "0.995", 0.5 -> "0.5"."""
    return repr(float(q))


@dataclass(frozen=True)
class EvalReport:
    """Metrics of one forecaster on one dataset's test part. Keys of the dicts are quantiles."""

    model: dict
    data: dict
    n_windows: int
    q_risk: dict[float, float]
    violation: dict[float, ViolationMetrics]
    baselines: dict[str, ViolationMetrics]
    alarm_quantile: float = ALARM_QUANTILE
    y_noise_std: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def lead_time_s(self) -> float | None:
        v = self.violation.get(self.alarm_quantile)
        return None if v is None else v.lead_time_s

    def to_dict(self) -> dict:
        d = {
            "model": self.model,
            "data": self.data,
            "n_windows": self.n_windows,
            "alarm_quantile": self.alarm_quantile,
            "q_risk": {qkey(q): round(v, 6) for q, v in self.q_risk.items()},
            "violation": {qkey(q): v.to_json() for q, v in self.violation.items()},
            "lead_time_s": self.lead_time_s,
            "baselines": {k: v.to_json() for k, v in self.baselines.items()},
            "y_noise_std": self.y_noise_std,
        }
        d.update(self.extra)
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=False)


def _reactive(w: WindowArrays, margin: float, dt_s: float) -> ViolationMetrics:
    y_now = w.y_past[:, -1]
    warn = y_now >= -margin
    actual = w.y_future.max(1) >= 0
    return violation_metrics(
        warn, actual, warn, y_now, w.y_future[:, 0], w.episode, w.origin, dt_s, margin
    )


def choose_margin(val: WindowArrays, dt_s: float) -> float:
    """The reactive margin with the best F3 on ``val`` (ties: the smallest margin)."""
    best_m, best_f = 0.0, -1.0
    for m in MARGIN_GRID:
        f = _reactive(val, float(m), dt_s).f3
        if f > best_f + 1e-12:
            best_m, best_f = float(m), f
    return best_m


def lead_matched_reactive(
    test: WindowArrays, lead_s: float | None, dt_s: float
) -> ViolationMetrics:
    """The reactive baseline at the smallest grid margin whose median lead time on ``test`` is
    at least ``lead_s`` (chosen on the test part itself: favours the baseline), for comparing
    F3 at an equal lead time. With no reachable lead, the largest margin."""
    best = None
    for m in MARGIN_GRID:
        best = _reactive(test, float(m), dt_s)
        if lead_s is None or (best.lead_time_s is not None and best.lead_time_s >= lead_s):
            break
    return best


METRIC_COLUMNS = {"cte": "y_cte_m", "he": "y_he_deg"}


def timelines(
    dataset, w: WindowArrays, warn: np.ndarray, target: str, h: int, dt_s: float
) -> list[Timeline]:
    """One alarm Timeline per episode of ``w`` (windows ordered by episode and origin, stride
    1): warnings of ``target`` from ``warn`` (N,) at the window origins, violations of both requirements
    from the dataset's metric columns over the origins and the last window's horizon. Times
    from the first origin; duration = the number of windows times ``dt_s``."""
    cols, off = dataset.columns, dataset.offsets
    first_row = {int(cols["episode"][off[i]]): int(off[i]) for i in range(len(off) - 1)}
    out = []
    cuts = np.flatnonzero(np.r_[True, w.episode[1:] != w.episode[:-1], True])
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        o0, o1 = int(w.origin[a]), int(w.origin[b - 1])
        t = np.arange(o1 + h - o0 + 1) * dt_s
        rows = first_row[int(w.episode[a])] + np.arange(o0, o1 + h + 1)
        viol = {
            r: intervals(t, cols[c][rows] >= 0.0) for r, c in METRIC_COLUMNS.items() if c in cols
        }
        warns = {target: intervals(t[: b - a], warn[a:b], end_s=(b - a) * dt_s)}
        out.append(Timeline((b - a) * dt_s, warns, viol))
    return out


def _rounded(cov: dict[float, float]) -> dict[str, float]:
    return {qkey(q): round(v, 6) for q, v in cov.items()}


def _interval(ci: dict[float, tuple[float, float]]) -> dict[str, list[float]]:
    return {qkey(q): [round(a, 6), round(b, 6)] for q, (a, b) in ci.items()}


def _events(dataset, w: WindowArrays, warn, target: str, h: int, dt_s: float) -> dict:
    tl = timelines(dataset, w, warn, target, h, dt_s)
    return alarm_event_metrics(tl, {target: h * dt_s})[target].to_json()


def perturb(w: WindowArrays, std: float, seed: int) -> WindowArrays:
    """Windows whose past metric carries i.i.d. Gaussian noise of ``std`` (target units), as the
    monitor's fused estimate would; targets stay the ground truth."""
    if std <= 0:
        return w
    rng = np.random.default_rng(seed)
    return w.with_y_past(w.y_past + rng.normal(0.0, std, size=w.y_past.shape))


def evaluate(
    forecaster: Forecaster,
    dataset,
    *,
    y_noise_std: float = 0.0,
    seed: int = 0,
    max_episodes: int | None = None,
    model_info: dict | None = None,
    data_info: dict | None = None,
) -> EvalReport:
    """Score ``forecaster`` on the test part of ``dataset`` (a ``models.dataset.Dataset``).

    ``y_noise_std`` (target units) perturbs the past metric fed to the forecaster and to the
    baselines (noise ablation); the truth is never perturbed.
    """
    spec = forecaster.spec
    k, h, dt = spec.context_length, spec.horizon, float(dataset.dt_s)
    test_w = make_windows(dataset, spec.schema, k, h, Part.TEST)
    val_w = make_windows(dataset, spec.schema, k, h, Part.VAL)
    n_episodes = dataset.n_episodes
    if max_episodes is not None and max_episodes < n_episodes:
        keep = np.unique(test_w.episode)[:max_episodes]
        test_w = test_w.subset(np.flatnonzero(np.isin(test_w.episode, keep)))
        val_w = val_w.subset(np.flatnonzero(np.isin(val_w.episode, keep)))
        n_episodes = int(len(keep))
    test = perturb(test_w, y_noise_std, seed)
    val = perturb(val_w, y_noise_std, seed + 1)
    cal = forecaster if isinstance(forecaster, CalibratedForecaster) else None
    raw_pred = (cal.base if cal else forecaster).predict_batch(test.batch())  # (N, h, Q)
    pred = cal.calibration.apply(raw_pred) if cal else raw_pred
    actual = test.y_future.max(1) >= 0
    y_now, y_next = test.y_past[:, -1], test.y_future[:, 0]
    risks = {q: q_risk(test.y_future, pred[:, :, i], q) for i, q in enumerate(spec.quantiles)}
    violation = {}
    events = {}
    for i, q in enumerate(spec.quantiles):
        if q < 0.5:
            continue
        warn = pred[:, :, i].max(1) >= 0
        violation[q] = violation_metrics(
            warn, actual, warn, y_now, y_next, test.episode, test.origin, dt
        )
        events[qkey(q)] = _events(dataset, test, warn, spec.target, h, dt)
    margin = choose_margin(val, dt) if len(val) else 0.0
    events["reactive"] = _events(dataset, test, y_now >= -margin, spec.target, h, dt)
    baselines = {"reactive": _reactive(test, margin, dt)}
    persist = _reactive(test, 0.0, dt)
    baselines["persistence"] = ViolationMetrics(**{**persist.__dict__, "margin": None})
    alarm = violation.get(ALARM_QUANTILE)
    matched = lead_matched_reactive(test, None if alarm is None else alarm.lead_time_s, dt)
    model = {
        "kind": spec.kind,
        "target": spec.target,
        "horizon": spec.horizon,
        "context_multiplier": spec.context_multiplier,
        "dt_s": spec.dt_s,
        **(model_info or {}),
    }
    data = {
        "seed": dataset.seed,
        "n_episodes": n_episodes,
        "part": "test",
        "episodes_with_violation": int(len(np.unique(test.episode[actual]))),
        **(data_info or {}),
    }
    extra = {"reactive_lead_matched": matched.to_json(), "events": events}
    levels = spec.quantiles
    cov = {"raw": _rounded(coverage(test.y_future, raw_pred, levels))}
    cov["raw_ci95"] = _interval(coverage_ci95(test.y_future, raw_pred, levels, test.episode))
    if cal:
        cov["calibrated"] = _rounded(coverage(test.y_future, pred, levels))
        cov["calibrated_ci95"] = _interval(coverage_ci95(test.y_future, pred, levels, test.episode))
        extra["calibration"] = {"method": cal.calibration.method, **cal.calibration.data}
        extra["violation_raw"] = {
            qkey(q): violation_metrics(
                w, actual, w, y_now, y_next, test.episode, test.origin, dt
            ).to_json()
            for i, q in enumerate(levels)
            if q >= 0.5
            for w in [raw_pred[:, :, i].max(1) >= 0]
        }
    extra["coverage"] = cov
    return EvalReport(
        model, data, len(test), risks, violation, baselines, ALARM_QUANTILE, y_noise_std, extra
    )
