"""Typed outputs of the monitor core: what one control cycle decided and why.

Everything here is a frozen dataclass or an Enum (DESIGN.md: no dicts travelling between rooms).
Time ``t_ns`` is integer nanoseconds on the driver's clock (monotonic live, log time in replay).
Units: SI inside (m, rad, m/s); the safety metric ``y`` and forecasts are in the requirement's
units (``Requirement.units``: metres for CTE, DEGREES for HE, as the models are trained).

The one conversion to JSON for the cycle log is :meth:`CycleResult.to_json_dict`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from companion.scenario import CloudCover, PeriodOfDay, Scenario

# MAV_SEVERITY has one definition, with the protocol; the core re-exports it (pure: no pymavlink).
from mavlink_io.statustext import Severity


class Requirement(Enum):
    """A safety requirement: ``|x| < threshold`` for x = cte (m) or he (deg).

    ``value`` is the model target name used by ``models.api.FeatureSchema.for_target``.
    """

    CTE = "cte"
    HE = "he"

    @property
    def label(self) -> str:
        """Upper-case short name used in alert texts ("CTE", "HE")."""
        return self.value.upper()

    @property
    def units(self) -> str:
        """Units of the safety metric and its forecasts: "m" (CTE) or "deg" (HE)."""
        return "m" if self is Requirement.CTE else "deg"

    @property
    def default_threshold(self) -> float:
        """The paper's thresholds: 5 m (CTE), 5 deg (HE), in :attr:`units`."""
        return 5.0

    @property
    def target(self) -> str:
        """The model target column: ``y_cte_m`` or ``y_he_deg``."""
        return "y_cte_m" if self is Requirement.CTE else "y_he_deg"


class AlertKind(Enum):
    """Why an alert was raised; lets drivers and reports count without parsing text."""

    PREDICTED_VIOLATION = "predicted_violation"  # WARNING: tail quantile crosses zero
    ESCALATION = "escalation"  # CRITICAL: persisting or imminent; an ActionRequest goes with it
    CLEAR = "clear"  # INFO: forecast back below zero for M cycles (hysteresis)
    HEALTH = "health"  # a health issue appeared (WARNING) or went away (INFO)
    EPISODE = "episode"  # NOTICE/INFO: taxi run started or ended


class HealthState(Enum):
    """Overall monitor health. DEGRADED: some checks fail but at least one requirement is still
    forecast; BLIND: no requirement can be forecast (no trustworthy decision is possible)."""

    OK = "ok"
    DEGRADED = "degraded"
    BLIND = "blind"


class HealthIssue(Enum):
    """One failing health check. Never silent: each appearance yields an Alert."""

    TELEMETRY_STALE = "telemetry_stale"  # no PositionFix within the telemetry timeout
    ESTIMATOR_SILENT = "estimator_silent"  # no EstimatorOutput within the estimator timeout
    ESTIMATOR_INVALID = "estimator_invalid"  # the last estimator output had NaN/inf values
    FUSION_DIVERGED = "fusion_diverged"  # filter reset after repeated gating or covariance blow-up
    GPS_GLITCH = "gps_glitch"  # recent fixes rejected by the Mahalanobis gate
    FORECASTER_DEADLINE = "forecaster_deadline"  # a forecast took longer than the deadline
    FORECASTER_ERROR = "forecaster_error"  # a forecaster raised or returned a bad shape/NaN
    SCHEMA_MISMATCH = "schema_mismatch"  # model spec does not match the live inputs
    UTC_UNKNOWN = "utc_unknown"  # no SYSTEM_TIME yet: period of day from the config fallback
    # the online adaptation of a decision threshold is at its bound (companion/adaptation.py):
    # this world differs from the training data more than adaptation may absorb
    ADAPTATION_SATURATED = "adaptation_saturated"


class PolicyState(Enum):
    """Per-requirement alert state machine (companion.policy)."""

    NOMINAL = "nominal"  # no predicted violation (or still debouncing one)
    WARNING = "warning"  # a WARNING was raised and the prediction persists
    CRITICAL = "critical"  # escalated; the action was requested
    IDLE = "idle"  # no forecast this cycle (no taxi run, not enough history, unhealthy)


class CycleTrigger(Enum):
    """What started a cycle."""

    ESTIMATOR = "estimator"  # a new EstimatorOutput (control mode on-estimator)
    TIMER = "timer"  # a fixed-rate tick from ``poll`` (control mode fixed-rate)
    HEALTH = "health"  # ``poll`` found a health change between control cycles


class NoForecastReason(Enum):
    """Why a requirement has no forecast this cycle."""

    NO_EPISODE = "no_episode"  # not taxiing on the runway
    WARMING_UP = "warming_up"  # fewer than context_length * dt seconds of history in this run
    NO_ESTIMATOR = "no_estimator"  # estimator silent/invalid: the window would be stale
    NO_POSITION = "no_position"  # fused state invalid (telemetry stale, coasted too long)
    DISABLED = "disabled"  # requirement disabled in config, or its model mismatches the schema
    FORECASTER_ERROR = "forecaster_error"  # the forecaster raised or returned garbage


@dataclass(frozen=True, slots=True)
class Alert:
    """A message for the operator (sent as STATUSTEXT live). ``text`` aims at <= 50 chars."""

    t_ns: int
    severity: Severity
    requirement: Requirement | None
    text: str
    kind: AlertKind
    issue: HealthIssue | None = None


@dataclass(frozen=True, slots=True)
class ActionRequest:
    """Ask the driver to act (which action is config: ``MonitorConfig.action``, mapped by the
    live app through the autopilot profile; replay and sim record it)."""

    t_ns: int
    requirement: Requirement
    reason: str


@dataclass(frozen=True, slots=True)
class FusedState:
    """The fused vehicle state in the runway frame at ``t_ns`` (propagated to the cycle time).

    ``valid`` is False when there is no position yet or the filter coasted past its limit.
    Variances are the filter's diagonal: ``cte_var_m2`` (m^2), ``he_var_rad2`` (rad^2).
    """

    t_ns: int
    valid: bool
    along_m: float
    cte_m: float
    cte_rate_mps: float
    he_rad: float
    he_rate_radps: float
    speed_mps: float
    cte_var_m2: float
    he_var_rad2: float


@dataclass(frozen=True, slots=True)
class Metric:
    """Safety metric of one requirement at the cycle time, in the requirement's units.

    ``actual`` is the fused (GPS/INS) value, ``estimated`` the learned component's output, both
    signed; ``y = |actual| - threshold`` (>= 0 is a violation now). NaN when unknown.
    """

    requirement: Requirement
    actual: float
    estimated: float
    threshold: float
    y: float

    @property
    def violated(self) -> bool:
        return self.y >= 0.0


@dataclass(frozen=True, slots=True)
class Forecast:
    """A forecaster's output for one requirement at one cycle.

    - ``quantiles``: shape (h, Q), y at t+dt..t+h*dt, in requirement units, ordered as
      ``levels``. Do not mutate.
    - ``q``: the decision quantile level (e.g. 0.995), ``tail``: its column, shape (h,).
    - ``tail_max``: max over the horizon of the q-quantile; ``predicted_violation`` is
      ``tail_max >= 0``; ``time_to_breach_s``: (first step with tail >= 0) * dt, else None.
    - ``latency_ns``: forecaster compute time measured with the injected timer.
    """

    requirement: Requirement
    t_ns: int
    dt_s: float
    levels: tuple[float, ...]
    quantiles: np.ndarray
    q: float
    tail: np.ndarray
    tail_max: float
    predicted_violation: bool
    time_to_breach_s: float | None
    latency_ns: int

    @classmethod
    def from_tail(
        cls,
        requirement: Requirement,
        t_ns: int,
        dt_s: float,
        levels: tuple[float, ...],
        quantiles: np.ndarray,
        q: float,
        tail: np.ndarray,
        latency_ns: int = 0,
    ) -> Forecast:
        """The Forecast whose decision column is ``tail`` (the model's column for ``q``, with
        any adaptation added): ``tail_max``, ``predicted_violation`` and ``time_to_breach_s``
        derived from it."""
        # h is a handful of steps: a Python scan beats three numpy reductions here.
        tail_list = tail.tolist()
        tail_max = max(tail_list)
        ttb = None
        if tail_max >= 0.0:
            ttb = next((i + 1) * dt_s for i, v in enumerate(tail_list) if v >= 0.0)
        return cls(
            requirement, t_ns, dt_s, levels, quantiles, q, tail, tail_max, tail_max >= 0.0, ttb,
            latency_ns,
        )  # fmt: skip


@dataclass(frozen=True, slots=True)
class RequirementDecision:
    """Per requirement: the policy state after this cycle and why there is no forecast."""

    requirement: Requirement
    state: PolicyState
    predicted_cycles: int  # consecutive cycles with a predicted violation
    clear_cycles: int  # consecutive cycles back below zero while warned
    no_forecast: NoForecastReason | None = None


@dataclass(frozen=True, slots=True)
class EpisodeInfo:
    """The taxi run the cycle belongs to (companion.tracker).

    ``index`` counts runs from 0 since start-up (-1: none yet). ``scenario`` holds the static
    covariates fixed at run start (None when no run is active). ``sun_elevation_deg`` is NaN
    while UTC is unknown.
    """

    active: bool
    index: int
    start_t_ns: int | None
    scenario: Scenario | None
    sun_elevation_deg: float
    utc_known: bool


@dataclass(frozen=True, slots=True)
class HealthReport:
    """Health after this cycle: overall state and the issues that are currently failing."""

    state: HealthState
    issues: tuple[HealthIssue, ...] = ()
    gps_rejected: int = 0  # total fixes rejected by the gate since start-up
    estimator_invalid: int = 0  # total NaN/inf estimator outputs dropped
    fusion_resets: int = 0
    deadline_misses: int = 0


@dataclass(frozen=True, slots=True)
class CycleResult:
    """Everything one control cycle saw and decided. ``metrics``/``forecasts``/``decisions``
    hold one entry per enabled requirement (CTE first); use :meth:`forecast` to look one up."""

    t_ns: int
    cycle: int  # cycle counter since start-up
    trigger: CycleTrigger
    fused: FusedState
    estimator_t_ns: int | None  # time of the estimator output used (None: none yet)
    metrics: tuple[Metric, ...]
    forecasts: tuple[Forecast, ...]
    decisions: tuple[RequirementDecision, ...]
    alerts: tuple[Alert, ...]
    actions: tuple[ActionRequest, ...]
    health: HealthReport
    episode: EpisodeInfo
    extra: tuple[tuple[str, float], ...] = field(default=())
    # (requirement, companion.adaptation.TrackerState): the decision threshold's adaptation
    adaptation: tuple = field(default=())
    # How soon before a predicted breach the action must come, from the vehicle's stopping
    # model and speed (companion/stopping.py); None: the constant rule (intervene_within_s).
    stop_needed_s: float | None = None

    def forecast(self, requirement: Requirement) -> Forecast | None:
        for f in self.forecasts:
            if f.requirement is requirement:
                return f
        return None

    def metric(self, requirement: Requirement) -> Metric | None:
        for m in self.metrics:
            if m.requirement is requirement:
                return m
        return None

    def decision(self, requirement: Requirement) -> RequirementDecision | None:
        for d in self.decisions:
            if d.requirement is requirement:
                return d
        return None

    def to_json_dict(self, include_timing: bool = True) -> dict:
        """A JSON-serialisable dict (plain types only) for the cycle log.

        ``include_timing=False`` drops forecaster latencies, the only field that depends on the
        machine, so two runs on the same inputs give byte-identical logs.
        """
        return _cycle_to_json(self, include_timing)


def _num(x: float | None) -> float | None:
    # JSON has no NaN/inf: write null.
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _cycle_to_json(r: CycleResult, include_timing: bool) -> dict:
    f = r.fused
    ep = r.episode
    sc = ep.scenario
    out: dict = {
        "t_ns": r.t_ns,
        "cycle": r.cycle,
        "trigger": r.trigger.value,
        "fused": {
            "valid": f.valid,
            "along_m": _num(f.along_m),
            "cte_m": _num(f.cte_m),
            "cte_rate_mps": _num(f.cte_rate_mps),
            "he_deg": _num(math.degrees(f.he_rad)),
            "he_rate_degps": _num(math.degrees(f.he_rate_radps)),
            "speed_mps": _num(f.speed_mps),
            "cte_sd_m": _num(math.sqrt(f.cte_var_m2) if f.cte_var_m2 >= 0 else math.nan),
            "he_sd_deg": _num(
                math.degrees(math.sqrt(f.he_var_rad2)) if f.he_var_rad2 >= 0 else math.nan
            ),
        },
        "estimator_t_ns": r.estimator_t_ns,
        "metrics": {
            m.requirement.value: {
                "actual": _num(m.actual),
                "estimated": _num(m.estimated),
                "threshold": m.threshold,
                "y": _num(m.y),
            }
            for m in r.metrics
        },
        "forecasts": {},
        "decisions": {
            d.requirement.value: {
                "state": d.state.value,
                "predicted_cycles": d.predicted_cycles,
                "clear_cycles": d.clear_cycles,
                "no_forecast": d.no_forecast.value if d.no_forecast else None,
            }
            for d in r.decisions
        },
        "alerts": [
            {
                "t_ns": a.t_ns,
                "severity": int(a.severity),
                "requirement": a.requirement.value if a.requirement else None,
                "kind": a.kind.value,
                "issue": a.issue.value if a.issue else None,
                "text": a.text,
            }
            for a in r.alerts
        ],
        "actions": [
            {"t_ns": a.t_ns, "requirement": a.requirement.value, "reason": a.reason}
            for a in r.actions
        ],
        "health": {
            "state": r.health.state.value,
            "issues": [i.value for i in r.health.issues],
            "gps_rejected": r.health.gps_rejected,
            "estimator_invalid": r.health.estimator_invalid,
            "fusion_resets": r.health.fusion_resets,
            "deadline_misses": r.health.deadline_misses,
        },
        "episode": {
            "active": ep.active,
            "index": ep.index,
            "start_t_ns": ep.start_t_ns,
            "sun_elevation_deg": _num(ep.sun_elevation_deg),
            "utc_known": ep.utc_known,
            "scenario": None
            if sc is None
            else {
                "period": PeriodOfDay(sc.period).name.lower(),
                "cloud": CloudCover(sc.cloud).name.lower(),
                "start_cte_m": _num(sc.start_cte_m),
                "start_he_deg": _num(math.degrees(sc.start_he_rad)),
            },
        },
    }
    for fc in r.forecasts:
        d = {
            "q": fc.q,
            "levels": list(fc.levels),
            "quantiles": [[_num(v) for v in row] for row in np.asarray(fc.quantiles).tolist()],
            "tail_max": _num(fc.tail_max),
            "predicted_violation": fc.predicted_violation,
            "time_to_breach_s": fc.time_to_breach_s,
        }
        if include_timing:
            d["latency_ms"] = fc.latency_ns / 1e6
        out["forecasts"][fc.requirement.value] = d
    if r.adaptation:
        out["adaptation"] = {req.value: st.to_json() for req, st in r.adaptation}
    if r.extra:
        out["extra"] = {k: _num(v) for k, v in r.extra}
    if r.stop_needed_s is not None:
        out["stop_needed_s"] = _num(r.stop_needed_s)
    return out
