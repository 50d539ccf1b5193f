"""Health through the core: every failing check is visible in the CycleResult and alerted once."""

from __future__ import annotations

import pytest
from core_synth import FakeForecaster, fixed_threshold_config, taxi_run

from companion.config import HealthConfig, default_config
from companion.core import MonitorCore
from companion.decisions import (
    AlertKind,
    HealthIssue,
    HealthState,
    NoForecastReason,
    Requirement,
    Severity,
)
from companion.health import HealthInputs, HealthMonitor


def _core(cfg=None):
    fc = {Requirement.CTE: FakeForecaster("cte"), Requirement.HE: FakeForecaster("he")}
    return MonitorCore(cfg or fixed_threshold_config(), fc, clock_ns=lambda: 0)


def _run(core, samples):
    return [r for s in samples if (r := core.feed(s)) is not None]


def _health_alerts(results):
    return [a for r in results for a in r.alerts if a.kind is AlertKind.HEALTH]


def test_gps_glitch_is_counted_alerted_and_does_not_cause_a_warning():
    results = _run(_core(), taxi_run(drift_start_s=None, duration_s=20.0, glitch_at_s=(12.0,)))
    assert results[-1].health.gps_rejected == 1
    texts = [a.text for a in _health_alerts(results)]
    assert texts == ["HEALTH GPS glitch rejected", "HEALTH ok: GPS glitch rejected"]
    assert not [a for r in results for a in r.alerts if a.kind is AlertKind.PREDICTED_VIOLATION]


def test_persistent_jump_resets_fusion_and_reports_divergence():
    samples = taxi_run(
        drift_start_s=None,
        duration_s=20.0,
        glitch_at_s=tuple(12.0 + 0.1 * i for i in range(8)),
        glitch_m=8.0,
    )
    results = _run(_core(), samples)
    assert results[-1].health.fusion_resets >= 1
    assert HealthIssue.FUSION_DIVERGED in {a.issue for a in _health_alerts(results)}


def test_missing_utc_during_a_run_is_a_notice_and_degrades():
    results = _run(_core(), taxi_run(drift_start_s=None, duration_s=5.0, utc_us=None))
    utc = [a for a in _health_alerts(results) if a.issue is HealthIssue.UTC_UNKNOWN]
    assert len(utc) == 1 and utc[0].severity is Severity.NOTICE
    assert results[-1].health.state is HealthState.DEGRADED


def test_healthy_run_is_ok_and_silent():
    results = _run(_core(), taxi_run(drift_start_s=None, duration_s=20.0))
    assert all(r.health.state is HealthState.OK for r in results)
    assert _health_alerts(results) == []


def test_poll_between_cycles_does_not_flap_health():
    core = _core()
    samples = taxi_run(drift_start_s=None, duration_s=10.0)
    flips = []
    for s in samples:
        core.feed(s)
        r = core.poll(s.t_ns)
        if r is not None:
            flips.append(r)
    assert flips == []


def test_one_hz_estimator_with_polls_between_outputs_does_not_flap():
    core = _core()
    flips = []
    for s in taxi_run(drift_start_s=None, duration_s=20.0, est_every=10):
        core.feed(s)
        if (r := core.poll(s.t_ns + 150_000_000)) is not None:  # up to 1.05 s after an output
            flips.append(r)
    assert flips == []


def test_stale_telemetry_before_any_fix_is_blind():
    core = _core()
    core.poll(0)
    r = core.poll(int(3e9))
    assert r is not None and r.health.state is HealthState.BLIND
    assert {HealthIssue.TELEMETRY_STALE, HealthIssue.ESTIMATOR_SILENT} <= set(r.health.issues)


def test_transient_issue_stays_raised_for_the_glitch_window_then_clears():
    hm = HealthMonitor(HealthConfig(glitch_window_s=2.0))

    def inputs(t_s, miss_s):
        return HealthInputs(
            int(t_s * 1e9),
            0,
            int(t_s * 1e9),
            int(t_s * 1e9),
            None,
            None,
            None,
            False,
            int(miss_s * 1e9),
            None,
            (),
            False,
            False,
        )

    _, a1, _ = hm.evaluate(inputs(1.0, 1.0))
    _, a2, _ = hm.evaluate(inputs(2.5, 1.0))
    report, a3, changed = hm.evaluate(inputs(3.5, 1.0))
    assert [a.text for a in a1] == ["HEALTH forecaster over deadline"]
    assert a2 == () and changed and report.state is HealthState.OK
    assert [a.severity for a in a3] == [Severity.INFO]


class _Broken(FakeForecaster):
    def __init__(self, target, mode):
        super().__init__(target)
        self.mode = mode

    def predict(self, window):
        if self.mode == "raise":
            raise RuntimeError("model blew up")
        q = super().predict(window)
        if self.mode == "nan":
            q[0, 0] = float("nan")
            return q
        return q[:, :3]  # wrong number of quantiles


@pytest.mark.parametrize("mode", ["raise", "nan", "shape"])
def test_misbehaving_forecaster_is_contained_and_reported(mode):
    fc = {Requirement.CTE: _Broken("cte", mode), Requirement.HE: FakeForecaster("he")}
    core = MonitorCore(default_config(), fc, clock_ns=lambda: 0)
    results = _run(core, taxi_run(duration_s=12.0, drift_start_s=None))
    last = results[-1]
    assert last.decision(Requirement.CTE).no_forecast is NoForecastReason.FORECASTER_ERROR
    assert last.forecast(Requirement.HE) is not None
    assert HealthIssue.FORECASTER_ERROR in last.health.issues
    assert last.health.state is HealthState.DEGRADED
