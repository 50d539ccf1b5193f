"""The shifted test worlds (bench/shifted_worlds.py) change what they say and nothing else."""

import math

import pytest

from bench.shifted_worlds import WORLDS, world_setup
from sim.perception import PerceptionParams


def test_yaw_offset_shifts_the_yaw_fields_and_not_the_track():
    from mavlink_io import streams as s
    from sim.emulator_telemetry import TelemetryBuilder
    from sim.scenarios import sample_scenarios
    from sim.world import TaxiWorld

    MSG_IDS = {
        "att": s.MSG_ATTITUDE,
        "gpi": s.MSG_GLOBAL_POSITION_INT,
        "hud": s.MSG_VFR_HUD,
        "gps": s.MSG_GPS_RAW_INT,
    }
    world = TaxiWorld(sample_scenarios(1, 3), seed=3, indices=[0])
    tel = TelemetryBuilder(world)
    before = {k: tel.message(v) for k, v in MSG_IDS.items()}
    tel.yaw_offset_rad = math.radians(2.0)
    after = {k: tel.message(v) for k, v in MSG_IDS.items()}
    d_yaw = math.degrees(math.remainder(after["att"].yaw - before["att"].yaw, 2 * math.pi))
    assert d_yaw == pytest.approx(2.0, abs=1e-9)
    assert (after["gpi"].hdg - before["gpi"].hdg) % 36000 == pytest.approx(200, abs=1)
    assert (after["hud"].heading - before["hud"].heading) % 360 in (1, 2, 3)
    # the track (GPS course, velocity, position) is the true one
    assert after["gps"].cog == before["gps"].cog
    assert (after["gpi"].vx, after["gpi"].vy, after["gpi"].lat) == (
        before["gpi"].vx,
        before["gpi"].vy,
        before["gpi"].lat,
    )


def test_each_world_changes_one_thing():
    p = PerceptionParams()
    assert world_setup("nominal") == (None, 0.0, None)
    wc, yaw, period = world_setup("estimator_error_1.5x")
    assert wc.perception.sd_cte_m == pytest.approx(1.5 * p.sd_cte_m)
    assert wc.perception.sd_he_deg == pytest.approx(1.5 * p.sd_he_deg)
    assert wc.perception.burst_hazard_per_s == p.burst_hazard_per_s and yaw == 0.0
    wc, _, _ = world_setup("no_heading_bursts")
    assert wc.perception.burst_hazard_per_s == (0, 0, 0)
    assert wc.perception.lock_hazard_per_s == p.lock_hazard_per_s
    assert world_setup("yaw_offset_2deg")[:2] == (None, 2.0)
    assert world_setup("night_only")[2].name == "NIGHT"
    assert len(WORLDS) == 5
    with pytest.raises(ValueError):
        world_setup("mars")


def test_no_heading_bursts_removes_the_bursts_a_nominal_draw_has():
    """The closed loop reports the bursts its world produced (bench.shifted_worlds prints
    them), so a no_heading_bursts draw is seen to differ from nominal: seed 90000 of the
    40-scenario draw has two bursts in the training world and none without them."""
    from bench.closed_loop import scenarios_for
    from companion.app import load_forecasters
    from companion.config import default_config
    from harness.sim_driver import run_closed_loop

    cfg = default_config()
    fc = load_forecasters(cfg, test_forecaster=True)[0]
    sc = scenarios_for(40, 90000, 4.0)[0]
    nominal = run_closed_loop(90000, cfg, fc, False, scenario=sc)
    wc, _, _ = world_setup("no_heading_bursts")
    without = run_closed_loop(90000, cfg, fc, False, scenario=sc, world_config=wc)
    assert nominal.heading_bursts == 2
    assert without.heading_bursts == 0
