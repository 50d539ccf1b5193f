"""bench.policy_sweep replays the alert policy on a run's recorded per-cycle inputs; the ADS
closed-loop bench (bench/closed_loop_ads.py) takes its headline enabled arm from that replay. Rule:
replaying the recorded inputs under the run's own policy gives the run's own alerts and action
requests, including the intervention gate's stopping-model lead (``stop_needed_s``), which a
replay without it would time differently."""

from __future__ import annotations

import dataclasses

import pytest

from companion.ads_config import ads_config
from companion.decisions import Requirement
from companion.scenario import Weather
from companion.testing_forecaster import TrendForecaster
from models.api import FeatureSchema


@pytest.fixture(scope="module")
def recorded():
    from bench.policy_sweep import record
    from sim.ads.scenarios import AdsScenario

    cfg = ads_config()
    fc = {
        Requirement.CTE: TrendForecaster(
            "cte", context_multiplier=1, schema=FeatureSchema.for_case("ads", "cte")
        )
    }
    run, rows = record(6, AdsScenario(Weather.FOG, 90.0), cfg, fc, max_s=60.0)
    return cfg, run, rows


def test_replay_under_the_runs_own_policy_reproduces_its_alerts_and_requests(recorded):
    from bench.policy_sweep import replay_policy

    cfg, run, rows = recorded
    assert run.outcomes, "the scenario must request the action (fog 90 %, seed 6 departs)"
    alerts, first, n_req = replay_policy(rows, cfg.policy_for(Requirement.CTE))
    assert n_req == len(run.outcomes)
    assert first[0] == pytest.approx(run.outcomes[0].t_ns / 1e9, abs=1e-9)
    kinds = [(round(t, 6), k) for t, k, r in alerts if r == "cte"]
    own = [(round(a.t_s, 6), a.kind) for a in run.alerts if a.requirement == "cte"]
    assert kinds == own


def test_the_recorded_stop_lead_is_what_times_the_request(recorded):
    """Without the recorded stop_needed_s the gate falls back to the constant
    intervene_within_s rule (2 s), while the rover's measured stop from the car's speed needs
    4.2 s: under a policy with no wait after the WARNING (the sweep's candidates) the request
    then comes later. The bench, before it recorded the lead, measured a rule the live monitor
    does not run."""
    from bench.policy_sweep import replay_policy

    cfg, _run, rows = recorded
    assert {round(n, 1) for *_, n in rows if n is not None} == {4.2}
    pol = dataclasses.replace(
        cfg.policy_for(Requirement.CTE), debounce_cycles=1, escalate_after_s=0.0
    )
    stripped = [(t, a, per, None) for t, a, per, _n in rows]
    _al, first_without, _n = replay_policy(stripped, pol)
    _al, first_with, _n = replay_policy(rows, pol)
    assert first_with is not None
    assert first_without is None or first_without[0] > first_with[0] + 0.05


def test_each_ads_run_s_monitor_is_told_that_run_s_weather():
    """Rule: the ADS bench's monitor forecasts with the run's own weather and intensity (the
    forecaster's static inputs), not configs/ads.yaml's example (fog 90 %). On a clear day the
    shipped model then sees no breach ahead and never asks for the HOLD; told fog 90 % it put
    the car 7 m off the centre within 3 s at q0.995 and stopped it (before the fix)."""
    from bench.closed_loop_ads import record_runs, told_the_weather
    from companion.app import load_forecasters
    from sim.ads.scenarios import AdsScenario

    cfg = ads_config()  # fog 90 %
    clear = AdsScenario(Weather.CLEAR, 0.0, 0.2)
    told = told_the_weather(cfg, clear)
    assert told.scenario.weather is Weather.CLEAR and told.scenario.intensity_pct == 0.0
    fc, _ = load_forecasters(cfg, False)  # the shipped default:ads
    ((_seed, _sc, run, rows),) = record_runs(cfg, fc, [clear], 90000, 40.0, progress=False)
    assert run.max_abs_cte_m < 1.0
    assert any(per[Requirement.CTE][0] is not None for _t, _a, per, _n in rows)  # it forecast
    assert not run.outcomes and not [a for a in run.alerts if a.requirement == "cte"]


def _forecast(levels, cols):
    import numpy as np

    from companion.decisions import Forecast

    q = np.column_stack(cols).astype(float)
    tail = q[:, -1]
    return Forecast(
        Requirement.CTE, 0, 1.0, tuple(levels), q, levels[-1], tail, float(tail.max()),
        bool(tail.max() >= 0), None, 0,
    )  # fmt: skip


def test_a_gate_level_between_the_models_is_interpolated_on_the_normal_score_scale():
    """Rule: the sweep replays an intervene_quantile the model does not produce (q0.8) on a
    column between its nearest levels, placed by the normal scores (z(0.8) / z(0.95) = 0.512
    of the way from q0.5 to q0.95); a level the model has, and a gate that is off, leave the
    forecast as it is."""
    from statistics import NormalDist

    import numpy as np

    from bench.policy_sweep import _with_level

    f = _forecast((0.5, 0.95, 0.995), ([-1.0, 0.0], [0.0, 2.0], [1.0, 3.0]))
    g = _with_level(f, 0.8)
    w = NormalDist().inv_cdf(0.8) / NormalDist().inv_cdf(0.95)
    assert g.levels == (0.5, 0.95, 0.995, 0.8)
    np.testing.assert_allclose(g.quantiles[:, -1], [-1.0 + w, 0.0 + 2.0 * w])
    np.testing.assert_array_equal(g.quantiles[:, :3], f.quantiles)
    assert g.q == f.q and g.tail is f.tail  # the decision quantile is untouched
    assert _with_level(f, 0.95) is f and _with_level(f, 0.0) is f
    assert _with_level(f, 0.3) is f  # below the model's levels: nothing to interpolate


def test_the_interpolated_level_times_the_gate_between_its_neighbours(recorded):
    """Rule: the stop gate on the interpolated q0.8 acts no earlier than on q0.95 and no
    later than on the median (the quantile paths are ordered, so their breach times are)."""
    from bench.policy_sweep import replay_policy

    cfg, _run, rows = recorded
    pol = dataclasses.replace(  # no waits: the gate alone times the request
        cfg.policy_for(Requirement.CTE), debounce_cycles=1, escalate_after_s=0.0
    )
    levels = next(p[Requirement.CTE][0].levels for *_, p, _n in rows if p[Requirement.CTE][0])
    if 0.5 not in levels or 0.95 not in levels:
        pytest.skip(f"the test forecaster's levels {levels} lack q0.5 or q0.95")
    t = {}
    for q in (0.95, 0.8, 0.5):
        _al, first, _n = replay_policy(rows, dataclasses.replace(pol, intervene_quantile=q))
        t[q] = first[0] if first else float("inf")
    assert t[0.95] <= t[0.8] <= t[0.5]
    assert t[0.95] < t[0.5]  # this fog run's paths are far enough apart to show it


def test_a_margin_change_moves_the_recorded_stop_lead(recorded):
    """Rule: ``margin_delta`` replays a change of stopping.margin_s as the recorded
    stop_needed_s plus the change: the same as rows recorded with that lead, and a larger
    margin never acts later."""
    from bench.policy_sweep import replay_policy

    cfg, _run, rows = recorded
    pol = dataclasses.replace(
        cfg.policy_for(Requirement.CTE), debounce_cycles=1, escalate_after_s=0.0
    )
    shifted = [(t, a, per, None if n is None else n - 2.0) for t, a, per, n in rows]
    assert replay_policy(rows, pol, margin_delta=-2.0) == replay_policy(shifted, pol)
    firsts = [replay_policy(rows, pol, margin_delta=d)[1] for d in (1.0, 0.0, -2.0)]
    times = [f[0] if f else float("inf") for f in firsts]
    assert times == sorted(times) and times[0] < times[-1]
