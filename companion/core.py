"""The pure decision core: typed samples in, a CycleResult out. No I/O, no wall clock.

Live app, replay and simulator all drive the same :class:`MonitorCore`:

    core = MonitorCore(cfg, {Requirement.CTE: cte_model, Requirement.HE: he_model})
    for sample in samples:                  # mavlink_io.samples types, t_ns on the driver clock
        result = core.feed(sample)          # a CycleResult on a control cycle, else None
        ...
        result = core.poll(now_ns)          # call periodically: fixed-rate cycles, health

Time comes only from sample ``t_ns`` and the ``now_ns`` argument, so the same inputs give the
same decisions. The one exception is the forecaster compute time, measured with the injected
``clock_ns`` against the deadline; pass a fake clock (e.g. ``lambda: 0``) for bit-exact
replays.

One cycle at time t: fused state propagated to t -> episode tracker -> metrics (fused actual and
estimator value per requirement) -> history row -> per requirement window -> forecaster ->
policy -> health. Estimator outputs are aligned to the fused state by propagating the filter to
the estimator's own timestamp.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping

import numpy as np

from companion.config import ControlMode, MonitorConfig
from companion.decisions import (
    ActionRequest,
    Alert,
    AlertKind,
    CycleResult,
    CycleTrigger,
    Forecast,
    FusedState,
    HealthIssue,
    HealthReport,
    Metric,
    NoForecastReason,
    Requirement,
    RequirementDecision,
    Severity,
)
from companion.errors import ConfigError
from companion.fusion import Fusion, HeadingSource
from companion.health import HealthInputs, HealthMonitor
from companion.policy import RequirementPolicy
from companion.scenario import CloudCover
from companion.tracker import EpisodeTracker, TrackerEvent
from companion.windows import (
    PAST_REAL_COLUMNS,
    STATIC_CAT_NAMES,
    STATIC_REAL_NAMES,
    TARGET_COLUMNS,
    History,
)
from mavlink_io.samples import (
    Attitude,
    EstimatorOutput,
    HudSample,
    PositionFix,
    Sample,
    SystemTime,
)
from models.api import Forecaster

_CARDINALITY = {"period": 3, "cloud": 4}


def check_spec(req: Requirement, forecaster: Forecaster, q: float) -> str | None:
    """Why ``forecaster`` cannot serve ``req`` with the live inputs (None: it can)."""
    spec = forecaster.spec
    sch = spec.schema
    if sch.target != req.target:
        return f"target {sch.target!r} != {req.target!r}"
    bad = [n for n in sch.past_real if n not in PAST_REAL_COLUMNS]
    if bad:
        return f"past_real {bad} not in {sorted(PAST_REAL_COLUMNS)}"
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


class _Slot:
    """Per-requirement wiring: forecaster, its input columns, policy, static arrays."""

    def __init__(self, req: Requirement, cfg: MonitorConfig, f: Forecaster | None, why: str | None):
        self.req = req
        self.threshold = cfg.requirement(req).threshold
        self.forecaster = f if why is None else None
        self.mismatch = why
        self.policy = RequirementPolicy(req, cfg.policy, cfg.action.acts)
        if self.forecaster is not None:
            spec = f.spec
            sch = spec.schema
            self.k = spec.context_length
            self.dt = spec.dt_s
            self.levels = tuple(spec.quantiles)
            self.qi = next(
                i for i, lv in enumerate(self.levels) if abs(lv - cfg.policy.quantile) < 1e-9
            )
            self.target_col = TARGET_COLUMNS[sch.target]
            self.past_cols = tuple(PAST_REAL_COLUMNS[n] for n in sch.past_real)
            self.cat_names = sch.static_cat
            self.real_names = sch.static_real
            self.static_cat = np.zeros(len(sch.static_cat), dtype=np.int64)
            self.static_real = np.zeros(len(sch.static_real), dtype=np.float64)


class MonitorCore:
    """One monitor: fusion, episode tracking, windows, forecasters, policy, health.

    - ``config``: validated :class:`MonitorConfig`.
    - ``forecasters``: one per enabled requirement; ``predict(window)`` -> (h, Q) in the
      requirement's units (m for CTE, deg for HE). A missing one raises ConfigError. A model
      whose ``spec`` does not match the live inputs (schema, target, quantile level) is not
      called: its requirement gets no forecasts (reason DISABLED) and health reports
      SCHEMA_MISMATCH with an alert at the first cycle, never a silent guess.
    - ``clock_ns``: monotonic timer used ONLY to measure forecaster compute time against
      ``config.health.forecaster_deadline_ms`` (default ``time.perf_counter_ns``).

    Control cycles: in ``ControlMode.ON_ESTIMATOR`` each valid new EstimatorOutput given to
    :meth:`feed` runs one at the estimator's time; in ``FIXED_RATE`` :meth:`poll` runs one every
    ``1/rate_hz`` s.
    """

    def __init__(
        self,
        config: MonitorConfig,
        forecasters: Mapping[Requirement, Forecaster],
        clock_ns: Callable[[], int] | None = None,
    ) -> None:
        self.config = config
        self._clock_ns = clock_ns or time.perf_counter_ns
        self.fusion = Fusion(config.runway, config.fusion)
        self.tracker = EpisodeTracker(config.runway, config.tracker, config.scenario)
        self.health = HealthMonitor(config.health)
        self._slots: list[_Slot] = []
        for req in config.enabled_requirements:
            f = forecasters.get(req)
            if f is None:
                raise ConfigError(
                    f"requirements.{req.value}: enabled but no forecaster given "
                    f"(expected one for each of {[r.value for r in config.enabled_requirements]})"
                )
            self._slots.append(_Slot(req, config, f, check_spec(req, f, config.policy.quantile)))
        usable = [s for s in self._slots if s.forecaster is not None]
        span = max((s.k + 1) * s.dt for s in usable) if usable else 1.0
        self.history = History(span, min((s.dt for s in usable), default=1.0))
        self._deadline_ns = int(config.health.forecaster_deadline_ms * 1e6)
        self._est_timeout_ns = int(config.health.estimator_timeout_s * 1e9)
        self._period_ns = int(round(1e9 / config.control.rate_hz))
        self._coast_ns = int(config.fusion.coast_s * 1e9)
        self._fixed = config.control.mode is ControlMode.FIXED_RATE
        self._dispatch = {
            PositionFix: self._on_position,
            Attitude: self._on_attitude,
            HudSample: self._on_hud,
            SystemTime: self._on_system_time,
            EstimatorOutput: self._on_estimator,
        }
        self._start_ns: int | None = None
        self._now_ns: int | None = None
        self._next_cycle_ns: int | None = None
        self._cycle = 0
        self._est: EstimatorOutput | None = None
        self._est_invalid = 0
        self._last_est_invalid_ns: int | None = None
        self._deadline_misses = 0
        self._last_miss_ns: int | None = None
        self._last_fc_error_ns: int | None = None
        self.last_vehicle = None  # latest VehicleState / GpsStatus / EkfStatus, for the driver
        self.last_gps = None
        self.last_ekf = None

    # -- inputs -----------------------------------------------------------------------------------
    def feed(self, sample: Sample) -> CycleResult | None:
        """Ingest one typed sample (PositionFix, Attitude, HudSample, GpsStatus, SystemTime,
        EkfStatus, VehicleState, EstimatorOutput) in non-decreasing ``t_ns`` order per stream
        (an out-of-order fix is ignored by fusion). Returns the CycleResult when the sample
        triggered a control cycle, else None."""
        t = sample.t_ns
        if self._start_ns is None:
            self._start_ns = t
        if self._now_ns is None or t > self._now_ns:
            self._now_ns = t
        handler = self._dispatch.get(type(sample))
        if handler is not None:
            return handler(sample)
        name = type(sample).__name__
        if name == "VehicleState":
            self.last_vehicle = sample
        elif name == "GpsStatus":
            self.last_gps = sample
        elif name == "EkfStatus":
            self.last_ekf = sample
        return None

    def poll(self, now_ns: int) -> CycleResult | None:
        """Advance the core's notion of time to ``now_ns`` (driver clock, ns). Runs a fixed-rate
        control cycle when one is due; otherwise returns a CycleResult with trigger HEALTH only
        when a health issue appeared or cleared (e.g. staleness), else None."""
        if self._start_ns is None:
            self._start_ns = now_ns
        if self._now_ns is None or now_ns > self._now_ns:
            self._now_ns = now_ns
        if self._fixed:
            if self._next_cycle_ns is None:
                self._next_cycle_ns = now_ns
            if now_ns >= self._next_cycle_ns:
                # Skip missed ticks instead of bursting to catch up.
                self._next_cycle_ns += self._period_ns * max(
                    1, (now_ns - self._next_cycle_ns) // self._period_ns + 1
                )
                return self._run_cycle(now_ns, CycleTrigger.TIMER)
        report, alerts, changed = self._health(now_ns, self.fusion.state_at(now_ns))
        if not changed:
            return None
        return self._result(now_ns, CycleTrigger.HEALTH, (), (), (), alerts, (), report)

    def set_cloud_cover(self, cloud: CloudCover) -> None:
        """Runtime override of the cloud-cover covariate; applies from the next taxi run."""
        self.tracker.set_cloud_cover(cloud)

    def _on_position(self, s: PositionFix) -> None:
        self.fusion.on_position(s.t_ns, s.lat_deg, s.lon_deg, s.vn_mps, s.ve_mps, s.heading_rad)

    def _on_attitude(self, s: Attitude) -> None:
        self.fusion.on_heading(s.t_ns, s.yaw_rad, HeadingSource.ATTITUDE)

    def _on_hud(self, s: HudSample) -> None:
        self.fusion.on_heading(s.t_ns, s.heading_rad, HeadingSource.HUD)
        self.fusion.on_groundspeed(s.t_ns, s.groundspeed_mps)

    def _on_system_time(self, s: SystemTime) -> None:
        self.tracker.on_system_time(s.t_ns, s.time_unix_usec)

    def _on_estimator(self, s: EstimatorOutput) -> CycleResult | None:
        if not (math.isfinite(s.cte_m) and math.isfinite(s.he_rad)):
            self._est_invalid += 1
            self._last_est_invalid_ns = s.t_ns
            return None
        if self._est is not None and s.t_ns < self._est.t_ns:
            return None
        self._est = s
        if self._fixed:
            return None
        return self._run_cycle(s.t_ns, CycleTrigger.ESTIMATOR)

    # -- the cycle --------------------------------------------------------------------------------
    def _utc_needed(self) -> bool:
        return (
            self.tracker.active
            and not self.tracker.utc_known
            and self.config.scenario.period is None
        )

    def _run_cycle(self, t: int, trigger: CycleTrigger) -> CycleResult:
        state = self.fusion.state_at(t)
        tracker = self.tracker
        alerts: list[Alert] = []
        ev = tracker.update(state)
        if ev is TrackerEvent.STARTED:
            self.history.reset()
            alerts.append(
                Alert(
                    t, Severity.INFO, None, f"Taxi run {tracker.index} started", AlertKind.EPISODE
                )
            )
            self._fill_static()
        elif ev is TrackerEvent.ENDED:
            for slot in self._slots:
                alerts.extend(slot.policy.end_episode(t))
            alerts.append(
                Alert(t, Severity.INFO, None, f"Taxi run {tracker.index} ended", AlertKind.EPISODE)
            )
        est = self._est
        est_fresh = est is not None and t - est.t_ns <= self._est_timeout_ns
        cte_est = est.cte_m if est is not None else math.nan
        he_est_deg = math.degrees(est.he_rad) if est is not None else math.nan
        he_deg = math.degrees(state.he_rad)
        if tracker.active and state.valid and est_fresh:
            cfg = self.config
            self.history.push(
                t,
                abs(state.cte_m) - cfg.cte.threshold,
                abs(he_deg) - cfg.he.threshold,
                cte_est,
                he_est_deg,
            )
        metrics = []
        forecasts = []
        decisions: list[RequirementDecision] = []
        actions: list[ActionRequest] = []
        for slot in self._slots:
            if slot.req is Requirement.CTE:
                actual, estimated = state.cte_m, cte_est
            else:
                actual, estimated = he_deg, he_est_deg
            metric = Metric(
                slot.req, actual, estimated, slot.threshold, abs(actual) - slot.threshold
            )
            metrics.append(metric)
            fc, reason = self._forecast(slot, t, state.valid, est_fresh)
            if fc is not None:
                forecasts.append(fc)
            decision, a, acts = slot.policy.step(t, fc, metric, reason)
            decisions.append(decision)
            alerts.extend(a)
            actions.extend(acts)
        report, health_alerts, _ = self._health(t, state)
        return self._result(
            t,
            trigger,
            tuple(metrics),
            tuple(forecasts),
            tuple(decisions),
            tuple(alerts) + health_alerts,
            tuple(actions),
            report,
            state,
        )

    def _fill_static(self) -> None:
        sc = self.tracker.scenario
        values = {
            "period": int(sc.period),
            "cloud": int(sc.cloud),
            "start_cte_m": sc.start_cte_m,
            "start_he_deg": math.degrees(sc.start_he_rad),
        }
        for slot in self._slots:
            if slot.forecaster is None:
                continue
            for i, n in enumerate(slot.cat_names):
                slot.static_cat[i] = values[n]
            for i, n in enumerate(slot.real_names):
                slot.static_real[i] = values[n]

    def _forecast(self, slot: _Slot, t: int, valid: bool, est_fresh: bool):
        if slot.forecaster is None:
            return None, NoForecastReason.DISABLED
        if not self.tracker.active:
            return None, NoForecastReason.NO_EPISODE
        if not valid:
            return None, NoForecastReason.NO_POSITION
        if not est_fresh:
            return None, NoForecastReason.NO_ESTIMATOR
        w = self.history.window(
            t, slot.k, slot.dt, slot.target_col, slot.past_cols, slot.static_cat, slot.static_real
        )
        if w is None:
            return None, NoForecastReason.WARMING_UP
        t0 = self._clock_ns()
        try:
            q = np.asarray(slot.forecaster.predict(w), dtype=np.float64)
        except Exception:  # an untrusted model must not take the monitor down; health says so
            self._last_fc_error_ns = t
            return None, NoForecastReason.FORECASTER_ERROR
        latency = self._clock_ns() - t0
        if latency > self._deadline_ns:
            self._deadline_misses += 1
            self._last_miss_ns = t
        if (
            q.ndim != 2
            or q.shape[1] != len(slot.levels)
            or q.shape[0] < 1
            or not np.isfinite(q).all()
        ):
            self._last_fc_error_ns = t
            return None, NoForecastReason.FORECASTER_ERROR
        tail = q[:, slot.qi]
        # h is a handful of steps: a Python scan beats three numpy reductions here.
        tail_list = tail.tolist()
        tail_max = max(tail_list)
        ttb = (
            next((i + 1) * slot.dt for i, v in enumerate(tail_list) if v >= 0.0)
            if tail_max >= 0.0
            else None
        )
        fc = Forecast(
            slot.req,
            t,
            slot.dt,
            slot.levels,
            q,
            self.config.policy.quantile,
            tail,
            tail_max,
            tail_max >= 0.0,
            ttb,
            latency,
        )
        return fc, None

    def _health(self, t: int, state: FusedState):
        fu = self.fusion
        # A covariance blow-up while fixes keep arriving is divergence, not a dropout.
        last_fix = fu.last_fix_ns
        fresh = last_fix is not None and t - last_fix <= self._coast_ns
        sd_exceeded = fresh and not state.cte_var_m2 <= self.config.fusion.max_cte_sd_m**2
        mism = tuple(s.req.label for s in self._slots if s.mismatch is not None)
        h = HealthInputs(
            t_ns=t,
            start_ns=self._start_ns if self._start_ns is not None else t,
            last_fix_ns=fu.last_fix_ns,
            last_estimator_ns=self._est.t_ns if self._est is not None else None,
            last_estimator_invalid_ns=self._last_est_invalid_ns,
            last_fusion_reset_ns=fu.last_reset_ns,
            last_gps_reject_ns=fu.last_reject_ns,
            fused_sd_exceeded=sd_exceeded,
            last_deadline_miss_ns=self._last_miss_ns,
            last_forecaster_error_ns=self._last_fc_error_ns,
            schema_mismatch=mism,
            utc_needed_unknown=self._utc_needed(),
            all_requirements_unusable=all(s.forecaster is None for s in self._slots),
            gps_rejected=fu.rejected,
            estimator_invalid=self._est_invalid,
            fusion_resets=fu.resets,
            deadline_misses=self._deadline_misses,
        )
        detail = {HealthIssue.SCHEMA_MISMATCH: ",".join(mism)} if mism else None
        return self.health.evaluate(h, detail)

    def _result(
        self,
        t,
        trigger,
        metrics,
        forecasts,
        decisions,
        alerts,
        actions,
        report: HealthReport,
        state=None,
    ) -> CycleResult:
        self._cycle += 1
        return CycleResult(
            t_ns=t,
            cycle=self._cycle,
            trigger=trigger,
            fused=state if state is not None else self.fusion.state_at(t),
            estimator_t_ns=self._est.t_ns if self._est is not None else None,
            metrics=metrics,
            forecasts=forecasts,
            decisions=decisions,
            alerts=tuple(alerts),
            actions=actions,
            health=report,
            episode=self.tracker.info,
        )
