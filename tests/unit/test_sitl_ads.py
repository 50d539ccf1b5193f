"""sim/sitl_ads.py without SITL: the circuit placed where the rover stands (a rigid motion of
the lake circuit, checked against an independent projection), and the driver's loop on a fake
ground station (run-up, the estimator's 10 Hz grid on the wire, departure and HOLD)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.ads_config import STEER_NAME
from companion.scenario import Weather
from geometry import LAKE_CIRCUIT
from geometry.enu import EnuFrame
from sim.ads.scenarios import AdsScenario
from sim.errors import SimError
from sim.sitl_ads import RUN_UP_M, AdsRun, circuit_for_start
from sim.sitl_gcs import Pose
from sim.sitl_sticks import STICKS

HOME = (-35.3632621, 149.1652374)  # ArduPilot SITL's default home (CMAC)


@pytest.mark.parametrize("heading_deg", [0.0, 37.0, 353.0, 180.0])
def test_the_circuit_starts_at_the_rover_pointing_its_way(heading_deg):
    """Rule: the rover at rest is on the centerline at along 0 with no heading error, and the
    circuit keeps its shape (length, the place of every point relative to the start)."""
    h = math.radians(heading_deg)
    tr = circuit_for_start(HOME, h)
    cur = tr.cursor()
    along, cte = cur.project(*HOME)
    assert abs(along) < 1e-6 and abs(cte) < 1e-6
    assert abs(cur.heading_error(h)) < 1e-6
    assert tr.length_m == pytest.approx(LAKE_CIRCUIT.length_m, rel=1e-6)
    # Independently: a point 100 m ahead and 3 m to the left of the start, in the rover's own
    # local frame, is at along 100, cte +3 on the placed circuit (the first 205 m are straight).
    ahead, left = 100.0, 3.0
    e = ahead * math.sin(h) - left * math.cos(h)
    n = ahead * math.cos(h) + left * math.sin(h)
    # (a local plane at the circuit's surface elevation, as the circuit's own frame: at 0 m
    # the metres would be 5e-5 longer, 5 mm in 100)
    frame = EnuFrame(HOME[0], HOME[1], LAKE_CIRCUIT.elevation_m)
    lat, lon = frame.from_enu(np.array([e]), np.array([n]))
    a2, c2 = cur.project(float(lat[0]), float(lon[0]))
    assert a2 == pytest.approx(100.0, abs=1e-3) and c2 == pytest.approx(3.0, abs=1e-3)
    # The whole lap, a rigid motion: every centerline point, seen from the start in the frame
    # of the start's tangent (ahead, left), is where it is on the template.
    s = np.linspace(0.0, LAKE_CIRCUIT.length_m, 40, endpoint=False)

    def local(track, start_lat_lon, h0):
        lat_p, lon_p = track.from_path(s, np.zeros_like(s))
        pe, pn = EnuFrame(*start_lat_lon, LAKE_CIRCUIT.elevation_m).to_enu(lat_p, lon_p)
        return pe * math.sin(h0) + pn * math.cos(h0), -pe * math.cos(h0) + pn * math.sin(h0)

    t_start = LAKE_CIRCUIT.from_path(0.0, 0.0)
    t_h0 = float(LAKE_CIRCUIT.heading_at(0.0))
    ref = local(LAKE_CIRCUIT, (float(t_start[0]), float(t_start[1])), t_h0)
    got = local(tr, HOME, h)
    assert np.allclose(got[0], ref[0], atol=0.01) and np.allclose(got[1], ref[1], atol=0.01)


def test_a_run_up_needs_a_straight():
    with pytest.raises(SimError, match="straight"):
        circuit_for_start(HOME, 0.0, anchor_along_m=200.0, straight_m=RUN_UP_M)


class _FakeGcs:
    """The ground station's surface that AdsRun uses."""

    def __init__(self) -> None:
        self.sim_s = 0.0
        self.mode = 1  # ACRO
        self.armed = True
        self.sent: list = []
        self.overrides: list = []

    def send(self, msg) -> None:
        self.sent.append((self.sim_s, msg))

    def rc_override(self, ch) -> None:
        self.overrides.append(ch)


def _drive(run: AdsRun, gcs: _FakeGcs, tr, lateral, until_s: float, speed=10.0, hold_at=None):
    """Poses along the placed circuit's straight at ``speed``, cte ``lateral(t)``, 50 ms."""
    t = 0.0
    along0 = 0.0
    while t < until_s and not run.done:
        along = along0 + speed * t
        cte = lateral(t)
        lat, lon = tr.from_path(np.array([along]), np.array([cte]))
        yaw = float(tr.heading_at(np.array([along]))[0])
        v = 0.0 if hold_at is not None and t > hold_at + 2.0 else speed
        gcs.sim_s = t
        if hold_at is not None and t >= hold_at:
            gcs.mode = 4
        run.step(Pose(t, float(lat[0]), float(lon[0]), yaw, v, yaw))
        t = round(t + 0.05, 10)
    return run.out


def test_the_estimate_goes_out_every_tenth_of_a_second_from_the_first_pose():
    """Rule: one NAMED_VALUE_FLOAT ADS_SA (degrees) per estimator period (0.1 s), as the ADS
    world's camera, from the first pose (a silent estimator during the run-up would be
    reported by the monitor); the run's own estimates (``out.estimates``) from world time 0."""
    gcs = _FakeGcs()
    tr = circuit_for_start(HOME, 0.3)
    run = AdsRun(gcs, STICKS["rover"], AdsScenario(Weather.CLEAR, 0.0), 1, tr, max_s=4.0)
    out = _drive(run, gcs, tr, lambda t: 0.0, until_s=12.0)
    t0 = RUN_UP_M / 10.0
    assert run.t0_sim == pytest.approx(t0, abs=0.051)
    times = [t for t, m in gcs.sent if m.name == STEER_NAME]
    assert times[0] == 0.0
    assert np.allclose(np.diff(times), 0.1, atol=0.051)
    after = [t for t in times if t >= run.t0_sim - 1e-9]
    assert out.estimates == len(after) == pytest.approx(4.0 / 0.1 + 1, abs=1)
    assert out.ended_by == "max_s" and out.first_departure_s is None


def test_departure_and_violation_are_the_worlds_and_end_the_run():
    """|cte| >= 5 m is the violation; beyond width/2 + half the car (7.5 m) the car is off the
    road, where the ADS world resets it: the SITL run ends there."""
    gcs = _FakeGcs()
    tr = circuit_for_start(HOME, 1.0)
    run = AdsRun(gcs, STICKS["rover"], AdsScenario(Weather.FOG, 90.0), 6, tr, max_s=60.0)
    t0 = RUN_UP_M / 10.0
    out = _drive(run, gcs, tr, lambda t: max(0.0, t - t0 - 2.0), until_s=30.0)
    assert out.first_cte_violation_s == pytest.approx(7.0, abs=0.06)
    assert out.first_departure_s == pytest.approx(9.5, abs=0.06)
    assert out.ended_by == "departed"


def test_hold_seen_on_the_heartbeat_and_the_rest_are_recorded():
    gcs = _FakeGcs()
    tr = circuit_for_start(HOME, 2.0)
    run = AdsRun(gcs, STICKS["rover"], AdsScenario(Weather.RAIN, 50.0), 3, tr, max_s=60.0)
    hold_at = RUN_UP_M / 10.0 + 3.0
    out = _drive(run, gcs, tr, lambda t: 1.0, until_s=30.0, hold_at=hold_at)
    assert out.action == "hold" and out.action_s == pytest.approx(3.0, abs=0.06)
    assert out.rest_s == pytest.approx(5.05, abs=0.06) and out.ended_by == "stopped"
    assert out.rest_cte_m == pytest.approx(1.0, abs=1e-3)


def test_the_run_config_tells_the_monitor_the_runs_weather_and_circuit(tmp_path):
    """Rule: the companion of an ADS run gets that run's weather and intensity (its forecaster's
    static inputs; configs/ads.yaml's example is fog 90 %) and the circuit as placed."""
    from companion.ads_config import ads_config
    from companion.config import load_config
    from sim.sitl_session import write_monitor_config

    tr = circuit_for_start(HOME, 0.7)
    path = write_monitor_config(
        tmp_path / "run.yaml", tr, "rover", AdsScenario(Weather.RAIN, 30.0), base=ads_config()
    )
    cfg = load_config(path)
    assert cfg.scenario.weather is Weather.RAIN and cfg.scenario.intensity_pct == 30.0
    assert cfg.runway.length_m == pytest.approx(tr.length_m, rel=1e-9)
    along, cte = cfg.runway.cursor().project(*HOME)
    assert abs(along) < 1e-6 and abs(cte) < 1e-6
    assert cfg.action.action.value == "hold"
