"""MonitorCore end to end on synthetic taxi runs with a fake forecaster (pure, no sockets)."""

from __future__ import annotations

import dataclasses
import io
import json

import numpy as np
import pytest
from core_synth import FakeForecaster, fixed_threshold_config, taxi_run, violation_time_s

from companion.config import ActionConfig, AutopilotProfile, FusionConfig, StopAction
from companion.config import default_config as _default_config
from companion.core import MonitorCore
from companion.cyclelog import CycleLogWriter, read_cycle_log
from companion.decisions import (
    AlertKind,
    CycleTrigger,
    NoForecastReason,
    PolicyState,
    Requirement,
    Severity,
)
from companion.scenario import PeriodOfDay


def default_config():
    """The defaults with the heading from ATTITUDE yaw only: the synthetic runs (core_synth)
    drive the heading error apart from the track, which course-over-ground fusion would follow
    instead (companion/fusion.py)."""
    return dataclasses.replace(_default_config(), fusion=FusionConfig(course_min_speed_mps=0.0))


def _core(cfg=None, **kw):
    cfg = cfg or default_config()
    fc = {Requirement.CTE: FakeForecaster("cte"), Requirement.HE: FakeForecaster("he")}
    return MonitorCore(cfg, fc, clock_ns=kw.get("clock_ns", lambda: 0))


def _run(core, samples):
    results = []
    for s in samples:
        r = core.feed(s)
        if r is not None:
            results.append(r)
    return results


def _alerts(results, kind=None):
    return [a for r in results for a in r.alerts if kind is None or a.kind is kind]


def test_warning_precedes_violation_by_at_least_one_second():
    results = _run(_core(), taxi_run())
    # The first alert: a WARNING, or at once the CRITICAL when the stop gate says the action
    # is due in a cycle the WARNING's debounce still holds back (debounce_holds_action False).
    warnings = [a for a in _alerts(results) if a.severity <= Severity.WARNING and a.requirement]
    assert warnings, "a drifting run must be warned about"
    first = warnings[0]
    assert first.requirement is Requirement.CTE
    lead_s = violation_time_s() - first.t_ns / 1e9
    assert lead_s >= 1.0
    assert first.text.startswith(("CTE breach in ", "CTE CRIT in ")) and "q97.5" in first.text
    assert len(first.text) <= 50


def test_one_hz_estimator_still_warns_at_least_one_second_ahead():
    results = _run(_core(), taxi_run(est_every=10))
    assert len(results) == 40  # one cycle per estimator output
    # The first alert (a WARNING, or at once the CRITICAL when the stop needs the action now:
    # cte has no debounce and no wait) and the one action both come >= 1 s before the breach.
    alerts = _alerts(results)
    first = next(a for a in alerts if a.severity in (Severity.WARNING, Severity.CRITICAL))
    assert violation_time_s() - first.t_ns / 1e9 >= 1.0
    actions = [a for r in results for a in r.actions]
    assert len(actions) == 1 and violation_time_s() - actions[0].t_ns / 1e9 >= 1.0


def test_heading_drift_is_warned_in_degrees_before_the_violation():
    # he grows 1 deg/s from 20 s: |he| reaches 5 deg at 25 s. No cte drift.
    core = _core()
    results = _run(core, taxi_run(drift_start_s=None, he_drift_degps=1.0))
    first = next(a for a in _alerts(results) if a.kind is AlertKind.PREDICTED_VIOLATION)
    assert first.requirement is Requirement.HE and first.text.startswith("HE breach")
    assert first.text.endswith("deg")
    assert 25.0 - first.t_ns / 1e9 >= 1.0
    m = results[-1].metric(Requirement.HE)
    assert m.actual == pytest.approx(19.9, abs=0.1) and m.estimated == pytest.approx(19.9, abs=0.01)
    w = core._slots[1].forecaster.windows[-1]  # the model sees he in degrees, as trained
    assert w.past_real[-1, 1] == pytest.approx(19.9, abs=0.01)
    assert w.y_past[-1] == pytest.approx(14.9, abs=0.1)


def test_escalation_requests_the_action_once_before_the_violation():
    results = _run(_core(), taxi_run())
    actions = [a for r in results for a in r.actions]
    assert len(actions) == 1
    assert actions[0].t_ns / 1e9 < violation_time_s()
    crit = _alerts(results, AlertKind.ESCALATION)
    assert len(crit) == 1 and crit[0].severity is Severity.CRITICAL


def test_warn_only_profile_escalates_without_action():
    cfg = dataclasses.replace(
        default_config(),
        action=ActionConfig(AutopilotProfile.ARDUPILOT_ROVER, StopAction.WARN_ONLY),
    )
    results = _run(_core(cfg), taxi_run())
    assert _alerts(results, AlertKind.ESCALATION)
    assert not [a for r in results for a in r.actions]


def test_nominal_run_raises_no_warning():
    results = _run(_core(fixed_threshold_config()), taxi_run(drift_start_s=None, duration_s=60.0))
    assert not [a for a in _alerts(results) if a.severity <= Severity.WARNING]
    assert not [a for r in results for a in r.actions]
    # It did forecast: the absence of warnings is not the absence of forecasts.
    assert sum(len(r.forecasts) for r in results) > 400


def test_two_runs_on_the_same_inputs_give_identical_logs():
    logs = []
    for _ in range(2):
        buf = io.StringIO()
        w = CycleLogWriter(buf, include_timing=False)
        for r in _run(_core(), taxi_run()):
            w.write(r)
        logs.append(buf.getvalue())
    assert logs[0] == logs[1]
    assert logs[0].count("\n") == 400


def test_cycle_log_lines_parse_and_carry_inputs_forecast_and_decision():
    buf = io.StringIO()
    w = CycleLogWriter(buf)
    for r in _run(_core(), taxi_run()):
        w.write(r)
    rows = list(read_cycle_log(io.StringIO(buf.getvalue())))
    last = rows[-1]
    assert set(last) >= {"fused", "metrics", "forecasts", "decisions", "alerts", "health"}
    assert len(last["forecasts"]["cte"]["quantiles"]) == 3
    assert last["decisions"]["cte"]["state"] == "critical"
    assert "latency_ms" in last["forecasts"]["cte"]
    json.dumps(rows)  # plain types only


def test_no_forecast_before_context_is_filled():
    results = _run(_core(), taxi_run(duration_s=12.0, drift_start_s=None))
    # Context k = 9 steps of 1 s: the first window needs 8 s of history in the run.
    early = [r for r in results if r.t_ns < 7.9e9]
    assert all(
        r.decision(Requirement.CTE).no_forecast is NoForecastReason.WARMING_UP for r in early[1:]
    )
    assert results[-1].forecast(Requirement.CTE) is not None
    assert results[-1].forecast(Requirement.CTE).quantiles.shape == (3, 7)


def test_window_holds_estimator_outputs_in_degrees_and_static_covariates():
    core = _core()
    _run(core, taxi_run(duration_s=12.0, drift_start_s=None))
    he_fc = core._slots[1].forecaster
    w = he_fc.windows[-1]
    assert w.y_past.shape == (9,) and w.past_real.shape == (9, 2)
    assert w.y_past == pytest.approx([-5.0] * 9, abs=0.05)  # he 0 deg: y = -5 deg
    assert list(w.static_cat) == [int(PeriodOfDay.MORNING), 0]


def test_outward_heading_input_is_the_fused_heading_signed_by_the_fused_cte():
    """Rule: a model asking for ``he_out_deg`` gets he * sign(cte) of the fused state (> 0
    while closing on the nearer edge), ``cte_est_out_m`` the estimate times the same sign, at
    the same steps as the other inputs."""
    cfg = default_config()
    fc = FakeForecaster("cte", past_real=("cte_est_m", "he_out_deg", "cte_est_out_m"))
    core = MonitorCore(cfg, {Requirement.CTE: fc, Requirement.HE: FakeForecaster("he")}, lambda: 0)
    results = _run(core, taxi_run(duration_s=30.0, he_drift_degps=0.4, he_drift_start_s=5.0))
    last = next(r for r in reversed(results) if r.forecast(Requirement.CTE) is not None)
    cte, he = last.metric(Requirement.CTE).actual, last.metric(Requirement.HE).actual
    w = fc.windows[-1]
    assert w.past_real.shape == (9, 3)
    assert abs(cte) > 1.0 and abs(he) > 1.0  # away from the centerline, heading off it
    side = 1.0 if cte > 0 else -1.0
    est = last.metric(Requirement.CTE).estimated
    # the same fused values through the window (float64: a few u64 of |value| <= 90 off, far
    # inside 1e-6; the 0.01 / 0.1 tolerances above are the filter's smoothing, not rounding)
    assert w.past_real[-1, 1] == pytest.approx(he * side, abs=1e-6)
    assert w.past_real[-1, 0] == pytest.approx(est, abs=1e-6)
    assert w.past_real[-1, 2] == pytest.approx(est * side, abs=1e-6)


def test_heading_oriented_inputs_are_signed_by_the_fused_heading_live():
    """Rule: the live history serves the he model's ``*_hdg_*`` inputs as the dataset defines
    them (models.api.DERIVED_PAST_REAL): the value times the sign of the fused he."""
    cfg = default_config()
    names = ("he_est_hdg_deg", "cte_est_hdg_m", "cte_hdg_m")
    fc = FakeForecaster("he", past_real=names)
    core = MonitorCore(cfg, {Requirement.CTE: FakeForecaster("cte"), Requirement.HE: fc}, lambda: 0)
    results = _run(core, taxi_run(duration_s=30.0, he_drift_degps=0.4, he_drift_start_s=5.0))
    last = next(r for r in reversed(results) if r.forecast(Requirement.HE) is not None)
    cte, he = last.metric(Requirement.CTE), last.metric(Requirement.HE)
    assert abs(he.actual) > 1.0
    s = 1.0 if he.actual > 0 else -1.0
    w = fc.windows[-1]
    assert w.past_real[-1] == pytest.approx([he.estimated * s, cte.estimated * s, cte.actual * s])


def test_gps_dropout_stops_forecasts_and_reports_stale_telemetry():
    core = _core()
    results = _run(core, taxi_run(drift_start_s=None, dropout=(15.0, 20.0)))
    mid = [r for r in results if 18.0e9 < r.t_ns < 19.9e9]
    assert mid and all(r.forecast(Requirement.CTE) is None for r in mid)
    assert all(r.decision(Requirement.CTE).no_forecast is NoForecastReason.NO_POSITION for r in mid)
    health = _alerts(results, AlertKind.HEALTH)
    assert any(a.text == "HEALTH telemetry stale" for a in health)
    # Stale but still coasting (first 2 s): degraded; beyond the coast: blind.
    assert any(r.health.state.value == "degraded" for r in results if 16.0e9 < r.t_ns < 17.0e9)
    assert all(r.health.state.value == "blind" for r in mid)
    assert any(a.text == "HEALTH ok: telemetry stale" for a in health)


def test_estimator_silence_is_reported_by_poll():
    core = _core()
    samples = taxi_run(drift_start_s=None, duration_s=20.0, estimator_silent=(10.0, 20.0))
    results = _run(core, samples)
    polled = core.poll(int(21e9))
    assert polled is not None and polled.trigger is CycleTrigger.HEALTH
    texts = [a.text for a in polled.alerts]
    assert "HEALTH estimator silent" in texts
    assert polled.health.state.value == "blind"
    assert core.poll(int(21.1e9)) is None  # no repeat while nothing changes
    assert results  # the run before the silence produced cycles


def test_nan_estimates_are_counted_and_dropped():
    core = _core()
    results = _run(core, taxi_run(drift_start_s=None, duration_s=15.0, nan_estimates_at_s=(11.0,)))
    assert results[-1].health.estimator_invalid == 1
    assert any(a.text == "HEALTH estimator output invalid" for a in _alerts(results))


def test_forecaster_over_deadline_is_reported_via_injected_clock():
    ticks = iter(range(0, 10**12, 30_000_000))  # every reading 30 ms later: each call "takes" 30 ms
    core = _core(clock_ns=lambda: next(ticks))
    results = _run(core, taxi_run(drift_start_s=None, duration_s=12.0))
    assert results[-1].health.deadline_misses > 0
    assert any(a.text == "HEALTH forecaster over deadline" for a in _alerts(results))


def test_schema_mismatch_disables_requirement_and_alerts():
    fc = {Requirement.CTE: FakeForecaster("he"), Requirement.HE: FakeForecaster("he")}
    core = MonitorCore(default_config(), fc, clock_ns=lambda: 0)
    results = _run(core, taxi_run(duration_s=12.0, drift_start_s=None))
    assert results[-1].decision(Requirement.CTE).no_forecast is NoForecastReason.DISABLED
    assert results[-1].forecast(Requirement.HE) is not None
    assert "schema_mismatch" in [i.value for i in results[-1].health.issues]
    assert any("schema mismatch CTE" in a.text for a in _alerts(results))
    ((req, why),) = core.model_mismatches
    assert req is Requirement.CTE and "y_he_deg" in why


def test_fixed_rate_mode_cycles_on_poll_only():
    cfg = default_config()
    cfg = dataclasses.replace(
        cfg, control=dataclasses.replace(cfg.control, mode=cfg.control.mode.FIXED_RATE, rate_hz=5.0)
    )
    core = _core(cfg)
    results = []
    for s in taxi_run(drift_start_s=None, duration_s=4.0):
        assert core.feed(s) is None
        r = core.poll(s.t_ns)
        if r is not None:
            results.append(r)
    timer = [r for r in results if r.trigger is CycleTrigger.TIMER]
    assert 19 <= len(timer) <= 21  # 4 s at 5 Hz


def test_run_end_clears_an_active_warning():
    core = _core()
    results = _run(core, taxi_run())
    assert results[-1].decision(Requirement.CTE).state is PolicyState.CRITICAL
    # The vehicle stops (e.g. HOLD): the run ends after stop_hold_s and the warning is cleared.
    from core_synth import KMWH_04

    from mavlink_io.samples import EstimatorOutput, PositionFix

    t0 = results[-1].t_ns
    lat, lon = KMWH_04.from_runway(300.0, 9.0)
    end = []
    for i in range(1, 60):
        t = t0 + i * 100_000_000
        core.feed(PositionFix(t, float(lat), float(lon), 360.0, 0.0, 0.0, None, 0))
        r = core.feed(EstimatorOutput(t + 1, 9.0, 0.0))
        end.append(r)
    texts = [a.text for r in end for a in r.alerts]
    assert "CTE clear: run ended" in texts and "Taxi run 0 ended" in texts


class _Low(FakeForecaster):
    """Under-forecasts by 1 (m / deg): every realised step exceeds its upper quantiles."""

    def predict(self, window):
        return super().predict(window) - 1.0


def test_adaptation_raises_an_under_forecasting_threshold_and_reports_saturation():
    """Rule: with adapt_step > 0 the decision quantile's forecast is raised by the tracked
    offsets (companion/adaptation.py) as misses accumulate, its state is in the cycle log,
    and an offset pinned at its bound raises HEALTH adaptation_saturated; with adapt_step 0
    the forecast is the model's and the live coverage is still measured."""
    from companion.config import config_from_dict
    from companion.decisions import HealthIssue

    samples = taxi_run(drift_start_s=None, duration_s=40.0)
    fc = lambda: {Requirement.CTE: _Low("cte"), Requirement.HE: FakeForecaster("he")}  # noqa: E731
    cfg = config_from_dict(
        {"requirements": {"cte": {"policy": {"adapt_step": 0.2, "adapt_bound": 0.3}}}}
    )
    results = _run(MonitorCore(cfg, fc(), lambda: 0), samples)
    last = next(r for r in reversed(results) if r.forecast(Requirement.CTE) is not None)
    f = last.forecast(Requirement.CTE)
    state = dict(last.adaptation)[Requirement.CTE]
    assert state.misses > 0 and max(state.offsets) == pytest.approx(0.3)  # at the bound
    assert (f.tail - f.quantiles[:, f.levels.index(f.q)]).min() > 0.2  # the raised threshold
    assert HealthIssue.ADAPTATION_SATURATED in last.health.issues
    texts = [a.text for a in _alerts(results, AlertKind.HEALTH)]
    assert "HEALTH alarm threshold adapted to its limit CTE" in texts
    logged = json.loads(json.dumps(last.to_json_dict()))["adaptation"]["cte"]
    assert logged["offsets"] == pytest.approx(list(state.offsets)) and not logged["coverage"] > 0.9
    off = _run(MonitorCore(fixed_threshold_config(), fc(), lambda: 0), samples)
    g = next(r for r in reversed(off) if r.forecast(Requirement.CTE) is not None)
    gf = g.forecast(Requirement.CTE)
    assert np.array_equal(gf.tail, gf.quantiles[:, gf.levels.index(gf.q)])
    gs = dict(g.adaptation)[Requirement.CTE]
    assert gs.updates > 20 and gs.offsets == (0.0, 0.0, 0.0) and gs.coverage < 0.5
