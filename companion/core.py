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

from companion.adaptation import TrackerState
from companion.config import ControlMode, MonitorConfig
from companion.decisions import (
    ActionRequest,
    Alert,
    AlertKind,
    CycleResult,
    CycleTrigger,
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
from companion.scenario import CloudCover
from companion.slots import RequirementSlot
from companion.stopping import StopKind, Stopping, StopWatcher
from companion.tracker import EpisodeTracker, TrackerEvent
from companion.windows import History
from mavlink_io.samples import (
    Attitude,
    EstimatorOutput,
    HudSample,
    PositionFix,
    Sample,
    SystemTime,
)
from models.api import Forecaster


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
        self._slots: list[RequirementSlot] = []
        for req in config.enabled_requirements:
            f = forecasters.get(req)
            if f is None:
                raise ConfigError(
                    f"requirements.{req.value}: enabled but no forecaster given "
                    f"(expected one for each of {[r.value for r in config.enabled_requirements]})"
                )
            self._slots.append(RequirementSlot(req, config, f))
        usable = [s for s in self._slots if s.forecaster is not None]
        span = max((s.k + 1) * s.dt for s in usable) if usable else 1.0
        self.history = History(span, min((s.dt for s in usable), default=1.0))
        self._est_timeout_ns = int(config.health.estimator_timeout_s * 1e9)
        # A steering-angle estimator (the lane-keeping ADS) instead of cte/he estimates.
        self._steering = config.mavlink.estimator_mapping().steer_name is not None
        self._period_ns = int(round(1e9 / config.control.rate_hz))
        self._coast_ns = int(config.fusion.coast_s * 1e9)
        self._fixed = config.control.mode is ControlMode.FIXED_RATE
        self._max_cte_var = config.fusion.max_cte_sd_m**2
        # Fixed at start-up (a slot's model is accepted or refused once): not rebuilt per poll.
        mism = tuple(s.req.label for s in self._slots if s.mismatch is not None)
        self._mismatch_labels = mism
        self._mismatch_detail = {HealthIssue.SCHEMA_MISMATCH: ",".join(mism)} if mism else None
        self._all_unusable = all(s.forecaster is None for s in self._slots)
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
        self.last_vehicle = None  # latest VehicleState / GpsStatus / EkfStatus, for the driver
        self.last_gps = None
        self.last_ekf = None
        # How the vehicle stops after the action (companion/stopping.py); None: the old rule.
        model = config.stopping.stop_model(config.action.profile, config.action.action)
        self.stopping = None
        self.stop_watcher = self._stop_mode = None
        self.stops: list = []  # StopObservation of every stop watched
        if model is not None and config.action.acts:
            period = 1.0 / config.control.rate_hz if self._fixed else 1.0
            c = config.stopping
            self.stopping = Stopping(model, period, c.learn, c.prior_stops)
            self.stop_watcher = StopWatcher(lateral=model.kind is StopKind.PILOT)
            self._stop_mode = _stop_mode(config)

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
            self._on_vehicle(sample)
            self.last_vehicle = sample
        elif name == "GpsStatus":
            self.last_gps = sample
            self.fusion.on_gps_fix(t, sample.fix_type)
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
        report, alerts, changed = self._health(now_ns)
        if not changed:
            return None
        return self._result(now_ns, CycleTrigger.HEALTH, (), (), (), alerts, (), report)

    @property
    def model_mismatches(self) -> tuple[tuple[Requirement, str], ...]:
        """(requirement, why) for each forecaster refused at start-up (log it once)."""
        return tuple((s.req, s.mismatch) for s in self._slots if s.mismatch is not None)

    def set_cloud_cover(self, cloud: CloudCover) -> None:
        """Runtime override of the cloud-cover covariate; applies from the next taxi run."""
        self.tracker.set_cloud_cover(cloud)

    def _on_vehicle(self, s) -> None:
        """The action taking effect (the stop mode, or disarmed) starts watching the stop."""
        w, prev = self.stop_watcher, self.last_vehicle
        if w is None or w.watching or prev is None or not self.tracker.active:
            return
        mode, armed = self._stop_mode
        began = (armed is False and prev.armed and not s.armed) or (
            mode is not None and s.custom_mode == mode and prev.custom_mode != mode
        )
        if began:
            st = self.fusion.state_at(s.t_ns)
            if st.valid:
                w.begin(s.t_ns, st.speed_mps, st.cte_m, st.cte_rate_mps)

    def _watch_stop(self, t: int, state: FusedState) -> None:
        w = self.stop_watcher
        if w is None or not w.watching or not state.valid:
            return
        obs = w.update(t, state.speed_mps, state.cte_m, state.cte_rate_mps)
        if obs is not None:
            self.stops.append(obs)
            self.stopping.observe(obs.equivalent_time_s)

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
        ok = (
            math.isfinite(s.steer_rad)
            if self._steering
            else math.isfinite(s.cte_m) and math.isfinite(s.he_rad)
        )
        if not ok:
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
        if ev is not TrackerEvent.NONE:  # a new or finished run: pending forecasts are dropped
            for slot in self._slots:
                if slot.tracker is not None:
                    slot.tracker.break_run()
        if ev is TrackerEvent.STARTED:
            self.history.reset()
            alerts.append(
                Alert(
                    t, Severity.INFO, None, f"Taxi run {tracker.index} started", AlertKind.EPISODE
                )
            )
            sc_cfg = self.config.scenario
            for slot in self._slots:
                slot.set_static(tracker.scenario, sc_cfg.weather, sc_cfg.intensity_pct)
        elif ev is TrackerEvent.ENDED:
            for slot in self._slots:
                alerts.extend(slot.policy.end_episode(t))
            alerts.append(
                Alert(t, Severity.INFO, None, f"Taxi run {tracker.index} ended", AlertKind.EPISODE)
            )
        est = self._est
        est_fresh = est is not None and t - est.t_ns <= self._est_timeout_ns
        if self._steering:  # no cte/he estimates (0 in the history: no model reads them)
            cte_est = he_est_deg = math.nan
            sa_deg = math.degrees(est.steer_rad) if est is not None else math.nan
        else:
            cte_est = est.cte_m if est is not None else math.nan
            he_est_deg = math.degrees(est.he_rad) if est is not None else math.nan
            sa_deg = 0.0
        he_deg = math.degrees(state.he_rad)
        if tracker.active and state.valid and est_fresh:
            cfg = self.config
            steering = self._steering
            self.history.push(
                t,
                abs(state.cte_m) - cfg.cte.threshold,
                abs(he_deg) - cfg.he.threshold,
                0.0 if steering else cte_est,
                0.0 if steering else he_est_deg,
                state.cte_m,
                he_deg,
                sa_deg,
            )
        self._watch_stop(t, state)
        needed = None
        if self.stopping is not None and state.valid:
            needed = self.stopping.needed_s(state.speed_mps)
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
            if slot.tracker is not None:  # score the forecasts whose steps have elapsed
                if tracker.active and state.valid:
                    slot.tracker.observe(t, metric.y)
                else:
                    slot.tracker.break_run()
            if not tracker.active:
                fc, reason = None, NoForecastReason.NO_EPISODE
            elif not state.valid:
                fc, reason = None, NoForecastReason.NO_POSITION
            elif not est_fresh:
                fc, reason = None, NoForecastReason.NO_ESTIMATOR
            else:
                fc, reason = slot.run(self.history, t, self._clock_ns)
            if fc is not None:
                forecasts.append(fc)
            decision, a, acts = slot.policy.step(t, fc, metric, reason, needed)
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
            self.adaptation_states(),
            stop_needed_s=needed,
        )

    # -- adaptation of the decision thresholds (companion/adaptation.py) -------------------------
    def adaptation_states(self) -> tuple[tuple[Requirement, TrackerState], ...]:
        """(requirement, state) of every requirement with a usable model."""
        return tuple((s.req, s.tracker.state()) for s in self._slots if s.tracker is not None)

    def restore_adaptation(self, states: Mapping[Requirement, TrackerState]) -> None:
        """Continue from persisted states (companion/adaptation_store.py); ValueError when one
        does not fit its requirement's model (decision quantile, horizon)."""
        for s in self._slots:
            if s.tracker is not None and s.req in states:
                s.tracker.restore(states[s.req])

    def reset_adaptation(self) -> None:
        """Forget every requirement's adaptation (offsets and counts to 0)."""
        for s in self._slots:
            if s.tracker is not None:
                s.tracker.reset()

    def _health(self, t: int, state: FusedState | None = None):
        """Health at ``t``; ``state`` the fused state at ``t`` when the caller has it (only its
        validity and cte variance are read, see :meth:`Fusion.validity_at`)."""
        fu = self.fusion
        if state is None:
            valid, cte_var = fu.validity_at(t)
        else:
            valid, cte_var = state.valid, state.cte_var_m2
        # A covariance blow-up while fixes keep arriving is divergence, not a dropout.
        last_fix = fu.last_fix_ns
        fresh = last_fix is not None and t - last_fix <= self._coast_ns
        sd_exceeded = fresh and not cte_var <= self._max_cte_var
        # Latest miss/error time and total misses over the slots, one loop (runs per poll).
        last_miss = last_error = None
        misses = 0
        for s in self._slots:
            m, e = s.last_miss_ns, s.last_error_ns
            if m is not None and (last_miss is None or m > last_miss):
                last_miss = m
            if e is not None and (last_error is None or e > last_error):
                last_error = e
            misses += s.deadline_misses
        saturated = tuple(
            s.req.label for s in self._slots if s.tracker is not None and s.tracker.saturated
        )
        detail = self._mismatch_detail
        if saturated:
            detail = {**(detail or {}), HealthIssue.ADAPTATION_SATURATED: ",".join(saturated)}
        h = HealthInputs(
            t_ns=t,
            start_ns=self._start_ns if self._start_ns is not None else t,
            # Until the first position, staleness counts from start, or from the GPS fix when
            # the autopilot started without one (no position was to be expected before it).
            last_fix_ns=fu.last_rx_ns if fu.last_rx_ns is not None else fu.fix_acquired_ns,
            last_estimator_ns=self._est.t_ns if self._est is not None else None,
            last_estimator_invalid_ns=self._last_est_invalid_ns,
            last_fusion_reset_ns=fu.last_reset_ns,
            last_gps_reject_ns=fu.last_reject_ns,
            fused_sd_exceeded=sd_exceeded,
            last_deadline_miss_ns=last_miss,
            last_forecaster_error_ns=last_error,
            schema_mismatch=self._mismatch_labels,
            utc_needed_unknown=self._utc_needed(),
            all_requirements_unusable=self._all_unusable,
            fused_valid=valid,
            gps_acquiring=fu.gps_fix is False and fu.last_rx_ns is None,
            gps_rejected=fu.rejected,
            estimator_invalid=self._est_invalid,
            fusion_resets=fu.resets,
            deadline_misses=misses,
            adaptation_saturated=saturated,
        )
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
        adaptation=(),
        stop_needed_s: float | None = None,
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
            adaptation=adaptation,
            stop_needed_s=stop_needed_s,
        )


def _stop_mode(config: MonitorConfig) -> tuple[int | None, bool | None]:
    """(custom mode, armed) that show the configured action on the vehicle's HEARTBEAT:
    (HOLD's number, None) for a mode, (None, False) for a disarm."""
    from mavlink_io.profiles import StopAction, profile_info

    a = config.action.action
    if a is StopAction.DISARM:
        return None, False
    info = profile_info(config.action.profile)
    return info.mode("HOLD" if a is StopAction.HOLD else "MANUAL"), None
