"""TaxiWorld: closed-loop behaviour, signs, overrides, determinism."""

import math

import numpy as np
import pytest

from companion.scenario import CloudCover, PeriodOfDay, Scenario
from geometry import KMWH_04
from sim.controller import ControllerParams, steering_command_rad
from sim.errors import SimError
from sim.perception import PerceptionParams
from sim.world import TaxiWorld, WorldConfig

PERFECT = WorldConfig(perception=PerceptionParams(perfect=True))


def _sc(cte=0.0, he_deg=0.0, period=PeriodOfDay.MORNING, cloud=CloudCover.NONE):
    return Scenario(period, cloud, cte, math.radians(he_deg))


def test_steering_law_steers_back_towards_centerline_in_our_convention():
    p = ControllerParams()
    # Left of the line (cte > 0) -> steer right (negative, angles > 0 left); nose left -> right.
    assert steering_command_rad(p, 2.0, 0.0) < 0
    assert steering_command_rad(p, 0.0, math.radians(3.0)) < 0
    assert steering_command_rad(p, -2.0, 0.0) > 0
    assert math.degrees(steering_command_rad(p, 1.0, math.radians(1.0))) == pytest.approx(-1.18)


def test_perfect_estimator_converges_to_centerline_and_never_violates():
    starts = [_sc(3.5, 0.0), _sc(-3.5, 0.0), _sc(0.0, 4.5), _sc(2.0, -4.0), _sc(-2.0, 4.0)]
    w = TaxiWorld(starts, config=PERFECT)
    worst_cte = np.abs(w.cte_m)
    worst_he = np.abs(w.he_rad)
    while not w.done.all():
        w.step()
        worst_cte = np.maximum(worst_cte, np.abs(w.cte_m))
        worst_he = np.maximum(worst_he, np.abs(w.he_rad))
    assert np.all(worst_cte < 5.0)
    assert np.all(np.degrees(worst_he) < 5.0)
    assert np.all(np.abs(w.cte_m) < 0.05)
    assert np.all(np.degrees(np.abs(w.he_rad)) < 0.1)


def test_nose_left_moves_aircraft_left():
    w = TaxiWorld([_sc(0.0, 3.0)], config=PERFECT)
    for _ in range(5):
        w.step()
    assert w.cte_m[0] > 0.0


def test_episode_covers_taxi_distance_in_about_200_s():
    w = TaxiWorld([_sc(0.0, 0.0)], config=PERFECT)
    w.run_until_done()
    assert w.done[0]
    assert 170.0 < w.t_s < 230.0
    assert w.along_m[0] - w.config.start_along_m >= w.taxi_distance_m[0]
    assert 4.5 < w.speed_mps[0] < 5.5


def test_estimates_are_produced_only_at_control_ticks():
    w = TaxiWorld([_sc(1.0, 0.0)], config=WorldConfig(control_period_s=0.5))
    assert w.n_estimates[0] == 1
    ticks = []
    for _ in range(40):
        w.step()
        ticks.append(bool(w.new_estimate[0]))
    assert sum(ticks) == 4 and w.n_estimates[0] == 5
    assert ticks[9] and not ticks[8]


def test_brake_coasts_the_vehicle_to_a_stop_and_pilot_recovers_from_a_locked_estimator():
    from sim.stops import Coast

    w = TaxiWorld([_sc(0.0, 0.0), _sc(0.0, 0.0)], config=PERFECT)
    coast = Coast(tau_s=1.9, dead_s=0.2, rest_mps=0.01)
    w.begin_stop(0, coast)
    v0, travelled, slow_s = float(w.speed_mps[0]), 0.0, None
    for _ in range(300):  # 15 s: an ArduRover HOLD coast from 5 m/s ends after ~11.8 s
        a0 = float(w.along_m[0])
        w.step()
        travelled += float(w.along_m[0]) - a0
        if slow_s is None and w.speed_mps[0] < 0.1:
            slow_s = w.t_s
    assert w.stopped[0] and not w.stopped[1]
    # the coast's travel: v0 (dead + tau) minus the rest term's share, within 3 %
    assert travelled == pytest.approx(v0 * (coast.dead_s + coast.tau_s), rel=0.03)
    assert slow_s == pytest.approx(coast.dead_s + coast.tau_s * math.log(v0 / 0.1), rel=0.05)
    # Fake a lock: estimator says 8 m to the right; the autopilot follows; the pilot does not.
    w2 = TaxiWorld([_sc(0.0, 0.0), _sc(0.0, 0.0)])
    w2.perception.state.lock_offset_m[:] = 8.0
    w2.perception.state.lock_target_m[:] = 8.0
    w2.pilot[1] = True
    for _ in range(1200):
        w2.step()
    assert w2.cte_m[0] > 5.0
    assert abs(w2.cte_m[1]) < 3.0


def test_lat_lon_and_heading_follow_runway_geometry():
    w = TaxiWorld([_sc(5.0, 0.0)], config=PERFECT)
    lat, lon = w.lat_lon()
    along, cte = KMWH_04.to_runway(lat, lon)
    assert along[0] == pytest.approx(w.config.start_along_m, abs=1e-3)
    assert cte[0] == pytest.approx(5.0, abs=1e-3)
    assert w.heading_rad[0] == pytest.approx(KMWH_04.heading_rad)


def test_vehicle_trajectory_does_not_depend_on_its_neighbours():
    sc = [_sc(2.0, 1.0, PeriodOfDay.NIGHT), _sc(-1.0, 0.0, PeriodOfDay.AFTERNOON)]
    both = TaxiWorld(sc, seed=7)
    alone = TaxiWorld(sc[1:], seed=7, indices=[1])
    for _ in range(400):
        both.step()
        alone.step()
    assert both.cte_m[1] == alone.cte_m[0]
    assert both.cte_est_m[1] == alone.cte_est_m[0]


def test_bad_timing_configuration_is_rejected():
    with pytest.raises(SimError, match="control_period_s"):
        WorldConfig(control_period_s=0.33)
    with pytest.raises(SimError, match="dt_s"):
        WorldConfig(dt_s=0.1)
