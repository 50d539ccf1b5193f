"""companion/stopping.py: the breach time, the time a stop needs, learning from observed stops,
and the intervention rule that uses them (companion/policy.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.config import PolicyConfig, StoppingConfig, default_config
from companion.decisions import Forecast, Metric, Requirement
from companion.policy import RequirementPolicy
from companion.stopping import (
    StopKind,
    StopModel,
    Stopping,
    StopWatcher,
    breach_time_s,
    measured_model,
)
from mavlink_io.profiles import AutopilotProfile, StopAction
from models.api import QUANTILES


def test_breach_time_is_interpolated_from_the_current_metric():
    # y now -1.0, then -0.5 at 1 s, +0.5 at 2 s: the path crosses 0 at 1.5 s
    assert breach_time_s(np.array([-0.5, 0.5, 1.0]), 1.0, -1.0) == pytest.approx(1.5)
    # already the first step: between now (-0.3) and 1 s (+0.7) -> 0.3 s
    assert breach_time_s(np.array([0.7, 1.0]), 1.0, -0.3) == pytest.approx(0.3)
    assert breach_time_s(np.array([-0.7, -0.1]), 1.0, -1.0) is None
    assert breach_time_s(np.array([0.2]), 1.0, 0.1) == 0.0  # violated now


def test_coast_needs_its_equivalent_time_whatever_the_speed_and_a_brake_depends_on_it():
    coast = StopModel(StopKind.COAST, dead_s=0.2, tau_s=1.9, latency_s=0.1)
    assert coast.needed_s(3.0, 1.0) == pytest.approx(0.1 + 2.1 + 1.0)
    assert coast.needed_s(6.0, 1.0) == coast.needed_s(3.0, 1.0)
    brake = StopModel(StopKind.BRAKE, dead_s=0.0, decel_mps2=2.0, latency_s=0.0)
    assert brake.equivalent_time_s(4.0) == pytest.approx(1.0)  # 4 m travelled from 4 m/s
    assert StopModel(StopKind.CONSTANT, within_s=2.0).needed_s(5.0, 1.0) == 2.0


def test_the_measured_rover_hold_matches_sitl_travel():
    """ArduRover HOLD from 5 m/s travelled 10.27 m in SITL (bench/sitl_calibrate.py)."""
    m = measured_model("ardupilot-rover", "hold")
    assert m.kind is StopKind.COAST
    assert 5.0 * m.equivalent_time_s(5.0) == pytest.approx(10.27, rel=0.1)


def test_observed_stops_refine_the_model_by_a_weighted_mean():
    s = Stopping(StopModel(StopKind.COAST, 0.2, 1.8), period_s=1.0, prior=1.0)
    s.observe(3.0)  # a stop that took longer than modelled (T_eq 2.0 configured)
    assert s.model.equivalent_time_s(5.0) == pytest.approx((2.0 + 3.0) / 2)
    s.observe(math.nan)  # ignored
    assert len(s.observed) == 1
    frozen = Stopping(StopModel(StopKind.COAST, 0.2, 1.8), period_s=1.0, learn=False)
    frozen.observe(3.0)
    assert frozen.model.tau_s == 1.8


def test_watcher_measures_an_exponential_coast_and_a_pilot_turning_back():
    w = StopWatcher()
    w.begin(0, 5.0, 4.0, 0.2)
    obs, v, t = None, 5.0, 0
    while obs is None:
        t += 50_000_000
        v *= math.exp(-0.05 / 2.0)
        obs = w.update(t, v, 4.0, 0.0)
    assert obs.equivalent_time_s == pytest.approx(2.0, rel=0.05)
    p = StopWatcher(lateral=True)
    p.begin(0, 5.0, -4.0, -0.4)  # right of the line, moving further right at 0.4 m/s
    assert p.update(500_000_000, 5.0, -4.2, -0.4) is None
    obs = p.update(1_000_000_000, 5.0, -4.3, 0.1)  # turned back after 0.3 m more
    assert obs.travel_m == pytest.approx(0.3) and obs.equivalent_time_s == pytest.approx(0.75)


def test_config_builds_the_measured_model_and_constant_means_the_old_rule():
    cfg = default_config()
    plane = cfg.stopping.stop_model(AutopilotProfile.ARDUPILOT_PLANE, StopAction.MANUAL)
    assert plane.kind is StopKind.PILOT
    rover = StoppingConfig(tau_s=2.5).stop_model(AutopilotProfile.ARDUPILOT_ROVER, StopAction.HOLD)
    assert rover.kind is StopKind.COAST and rover.tau_s == 2.5 and rover.dead_s == 0.2
    assert (
        StoppingConfig(model="constant").stop_model(
            AutopilotProfile.ARDUPILOT_ROVER, StopAction.HOLD
        )
        is None
    )


def test_the_margin_adds_to_the_time_the_stop_needs():
    # Rule: needed = latency + the stop's equivalent time + one control period + margin_s
    # (the margin: what the straight-stop model leaves out; 1 s by default, from SITL).
    m = StopModel(StopKind.COAST, dead_s=0.2, tau_s=1.9, latency_s=0.1)
    assert m.needed_s(5.0, 1.0) == pytest.approx(3.2)
    hold = StoppingConfig().stop_model(AutopilotProfile.ARDUPILOT_ROVER, StopAction.HOLD)
    bare = StoppingConfig(margin_s=0.0).stop_model(
        AutopilotProfile.ARDUPILOT_ROVER, StopAction.HOLD
    )
    assert hold.margin_s == 1.0
    assert hold.needed_s(5.0, 1.0) == pytest.approx(bare.needed_s(5.0, 1.0) + 1.0)


def test_a_negative_margin_is_a_config_error(tmp_path):
    from companion.config import ConfigError, load_config

    p = tmp_path / "m.yaml"
    p.write_text("version: 1\nstopping: {margin_s: -1}\n")
    with pytest.raises(ConfigError, match="margin_s"):
        load_config(p)


def _forecast(q95_path, q=0.995):
    h = len(q95_path)
    qs = np.zeros((h, len(QUANTILES)))
    for i, lv in enumerate(QUANTILES):
        qs[:, i] = np.asarray(q95_path) + (lv - 0.95) * 4.0  # ordered levels around q0.95
    qi = QUANTILES.index(q)
    tail = qs[:, qi]
    hit = np.flatnonzero(tail >= 0)
    ttb = float(hit[0] + 1) if hit.size else None
    return Forecast(
        Requirement.CTE, 0, 1.0, tuple(QUANTILES), qs, q, tail, float(tail.max()),
        bool(tail.max() >= 0), ttb, 0,
    )  # fmt: skip


def _acts(needed):
    pol = RequirementPolicy(Requirement.CTE, PolicyConfig(debounce_cycles=1), act=True)
    m = Metric(Requirement.CTE, 4.0, 4.0, 5.0, -1.0)
    fired = []
    # q0.95 breaches at 3.5 s (interpolated), then one cycle later at 2.5 s
    for k, path in enumerate(([-0.9, -0.7, -0.2, 0.3, 0.5], [-0.7, -0.2, 0.3, 0.5, 0.6])):
        _d, _a, acts = pol.step(k * 1_000_000_000, _forecast(path), m, None, needed)
        fired.append(bool(acts))
    return fired


def test_the_stop_aware_rule_acts_while_the_stop_still_fits():
    assert _acts(needed=3.2) == [False, True]  # the first forecast's 3.5 s > 3.2 s; then 2.5 s
    assert _acts(needed=4.0) == [False, True]  # WARNING first (debounce), then act at once
    assert _acts(needed=2.0) == [False, False]  # 2.5 s left: not yet
    assert _acts(needed=None) == [False, False]  # old rule: (step 3) * 1 s > 2 s
