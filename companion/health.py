"""Health checks of the monitor itself: never silent about not being able to monitor.

The core gathers the facts (:class:`HealthInputs`) at each cycle or poll; :class:`HealthMonitor`
turns them into the set of failing :class:`HealthIssue` s, the overall :class:`HealthState`
and an Alert whenever an issue appears (WARNING, NOTICE for UTC) or clears (INFO). BLIND means
no forecast is possible: the estimator is silent, or telemetry is stale beyond the fusion's
coasting, or no model fits; stale telemetry while still coasting is DEGRADED.

Transient faults (a rejected fix, a NaN estimate, a late forecast, a filter reset) keep their
issue raised for ``glitch_window_s`` after the last occurrence, which also debounces the alerts:
a forecaster that misses its deadline every other cycle yields one alert, not a flood.
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.config import HealthConfig
from companion.decisions import (
    Alert,
    AlertKind,
    HealthIssue,
    HealthReport,
    HealthState,
    Severity,
)

_TEXT: dict[HealthIssue, str] = {
    HealthIssue.TELEMETRY_STALE: "telemetry stale",
    HealthIssue.ESTIMATOR_SILENT: "estimator silent",
    HealthIssue.ESTIMATOR_INVALID: "estimator output invalid",
    HealthIssue.FUSION_DIVERGED: "fusion diverged, reset",
    HealthIssue.GPS_GLITCH: "GPS glitch rejected",
    HealthIssue.FORECASTER_DEADLINE: "forecaster over deadline",
    HealthIssue.FORECASTER_ERROR: "forecaster failed",
    HealthIssue.SCHEMA_MISMATCH: "model/input schema mismatch",
    HealthIssue.UTC_UNKNOWN: "no UTC time, period guessed",
    HealthIssue.ADAPTATION_SATURATED: "alarm threshold adapted to its limit",
}
_ORDER = tuple(HealthIssue)  # report and alert order: the Enum's


@dataclass(frozen=True, slots=True)
class HealthInputs:
    """Facts at ``t_ns`` (driver clock). Times are None when the event never happened."""

    t_ns: int
    start_ns: int  # first time the core saw anything: staleness counts from here
    last_fix_ns: int | None  # last position fix received (accepted or gated)
    last_estimator_ns: int | None
    last_estimator_invalid_ns: int | None
    last_fusion_reset_ns: int | None
    last_gps_reject_ns: int | None
    fused_sd_exceeded: bool  # covariance above the limit while fixes are fresh
    last_deadline_miss_ns: int | None
    last_forecaster_error_ns: int | None
    schema_mismatch: tuple[str, ...]  # requirement labels whose model does not fit
    utc_needed_unknown: bool  # a taxi run is active and UTC is unknown
    all_requirements_unusable: bool  # every enabled requirement has a mismatched model
    fused_valid: bool = True  # the fused state is still usable (coasting through a dropout)
    # The autopilot reports no GPS fix and has had none since start (start-up, GPS acquiring):
    # no position is expected yet, so waiting for one is not stale telemetry.
    gps_acquiring: bool = False
    gps_rejected: int = 0
    estimator_invalid: int = 0
    fusion_resets: int = 0
    deadline_misses: int = 0
    adaptation_saturated: tuple[str, ...] = ()  # requirement labels (companion/adaptation.py)


class HealthMonitor:
    """Evaluates :class:`HealthInputs` into a report plus transition alerts."""

    def __init__(self, cfg: HealthConfig) -> None:
        self.cfg = cfg
        self._telemetry_ns = int(cfg.telemetry_timeout_s * 1e9)
        self._estimator_ns = int(cfg.estimator_timeout_s * 1e9)
        self._window_ns = int(cfg.glitch_window_s * 1e9)
        self.active: frozenset[HealthIssue] = frozenset()
        self._report: HealthReport | None = None
        self._key: tuple | None = None

    def _recent(self, t_ns: int, when: int | None) -> bool:
        return when is not None and t_ns - when <= self._window_ns

    def issues(self, h: HealthInputs) -> frozenset[HealthIssue]:
        t = h.t_ns
        out: set[HealthIssue] = set()
        last_fix = h.last_fix_ns if h.last_fix_ns is not None else h.start_ns
        if not h.gps_acquiring and t - last_fix > self._telemetry_ns:
            out.add(HealthIssue.TELEMETRY_STALE)
        est = h.last_estimator_ns if h.last_estimator_ns is not None else h.start_ns
        if t - est > self._estimator_ns:
            out.add(HealthIssue.ESTIMATOR_SILENT)
        if self._recent(t, h.last_estimator_invalid_ns):
            out.add(HealthIssue.ESTIMATOR_INVALID)
        if self._recent(t, h.last_fusion_reset_ns) or h.fused_sd_exceeded:
            out.add(HealthIssue.FUSION_DIVERGED)
        if self._recent(t, h.last_gps_reject_ns):
            out.add(HealthIssue.GPS_GLITCH)
        if self._recent(t, h.last_deadline_miss_ns):
            out.add(HealthIssue.FORECASTER_DEADLINE)
        if self._recent(t, h.last_forecaster_error_ns):
            out.add(HealthIssue.FORECASTER_ERROR)
        if h.schema_mismatch:
            out.add(HealthIssue.SCHEMA_MISMATCH)
        if h.utc_needed_unknown:
            out.add(HealthIssue.UTC_UNKNOWN)
        if h.adaptation_saturated:
            out.add(HealthIssue.ADAPTATION_SATURATED)
        return frozenset(out)

    def evaluate(self, h: HealthInputs, detail: dict[HealthIssue, str] | None = None):
        """-> (HealthReport, alerts tuple, changed flag). ``detail`` adds text to an issue's
        alert (e.g. which requirement's model mismatches)."""
        now = self.issues(h)
        counters = (h.gps_rejected, h.estimator_invalid, h.fusion_resets, h.deadline_misses)
        key = (counters, h.fused_valid, h.all_requirements_unusable)
        if now == self.active and self._report is not None and key == self._key:
            return self._report, (), False  # the common cycle: nothing changed
        appeared = [i for i in _ORDER if i in now and i not in self.active]
        cleared = [i for i in _ORDER if i in self.active and i not in now]
        self.active = now
        alerts = []
        for i in appeared:
            sev = Severity.NOTICE if i is HealthIssue.UTC_UNKNOWN else Severity.WARNING
            extra = (detail or {}).get(i) or ""
            text = f"HEALTH {_TEXT[i]}{' ' + extra if extra else ''}"
            alerts.append(Alert(h.t_ns, sev, None, text, AlertKind.HEALTH, i))
        for i in cleared:
            alerts.append(
                Alert(h.t_ns, Severity.INFO, None, f"HEALTH ok: {_TEXT[i]}", AlertKind.HEALTH, i)
            )
        if not now:
            state = HealthState.OK
        elif (
            HealthIssue.ESTIMATOR_SILENT in now
            or (HealthIssue.TELEMETRY_STALE in now and not h.fused_valid)
            or h.all_requirements_unusable
        ):
            state = HealthState.BLIND
        else:
            state = HealthState.DEGRADED
        self._report = HealthReport(state, tuple(i for i in _ORDER if i in now), *counters)
        self._key = key
        return self._report, tuple(alerts), bool(appeared or cleared)
