"""ArduRover SITL with the companion on serial1 and our ground station + learned component on
serial0: identity and routing, stream rates, HOLD accepted and held, a refused command reported
as refused, and a cte violation that happens without the monitor prevented with it.

One SITL instance serves the module. The closed-loop pair (warnings-only arm, then the action
enabled) runs one violating scenario; the other tests read what those two runs recorded.
"""

from __future__ import annotations

import math

import pytest
from _sitl_util import run_unstalled

from mavlink_io.commands import MavCmd, MavResult
from sim.sitl_gcs import SitlTimeout
from sim.sitl_session import bench_scenarios

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(420)]

# Scenario 4 of the closed-loop bench's draw 5000 (world seed 5004): the estimator slides onto
# a parallel line; without the monitor the rover crosses 5 m, with it HOLD stops it short.
SEED0, N, INDEX = 5000, 60, 4
HOLD, ACRO, AUTO = 4, 1, 10


@pytest.fixture(scope="module")
def pair(rover_session):
    """(warnings-only run, action-enabled run) of the violating scenario."""
    sc = bench_scenarios(N, SEED0, 4.0)[INDEX]
    seed = SEED0 + INDEX
    off = run_unstalled(rover_session, sc, seed, monitor=True, action_enabled=False, max_s=50)
    on = run_unstalled(
        rover_session, sc, seed, monitor=True, action_enabled=True, max_s=50, record_tlog=True
    )
    return off, on


def test_gcs_on_serial0_sees_the_companion_heartbeat_and_statustext(pair):
    _off, on = pair
    assert on.companion_heartbeat == (18, 8)  # MAV_TYPE_ONBOARD_CONTROLLER, AUTOPILOT_INVALID
    assert on.companion_component == 191
    texts = [t.text for t in on.gcs_texts]
    # Only what a pilot needs reaches the ground station: the breach, not the taxi run's start
    # (the pilot's own doing: cycle log only, companion.actions.for_pilot).
    assert not any("Taxi run" in t for t in texts), texts
    assert any("CTE" in t and ("breach" in t or "CRIT" in t) for t in texts), texts


def test_streams_arrive_at_the_rates_the_companion_asked_for(pair):
    from mavlink_io.streams import DEFAULT_RATES_HZ
    from mavlink_io.tlog import read_tlog

    _off, on = pair
    names = {33: "GLOBAL_POSITION_INT", 30: "ATTITUDE", 74: "VFR_HUD", 24: "GPS_RAW_INT"}
    names.update({2: "SYSTEM_TIME", 193: "EKF_STATUS_REPORT"})
    boot_s = None
    seen: dict[str, list[float]] = {n: [] for n in names.values()}
    with open(on.workdir / "run.tlog", "rb") as f:
        for _t, p in read_tlog(f):
            if p.bad or (p.src_system, p.src_component) != (1, 1):
                continue
            tb = getattr(p._py, "time_boot_ms", None)
            if tb is not None:
                boot_s = tb / 1000.0
            if p.name in seen and boot_s is not None:
                seen[p.name].append(boot_s)
    for mid, hz in DEFAULT_RATES_HZ.items():
        ts = seen[names[mid]]
        ts = [t for t in ts if t >= ts[0] + 5.0]  # after the request took effect
        span = ts[-1] - ts[0]
        assert span > 20.0, (names[mid], span)
        rate = (len(ts) - 1) / span
        # +-10 %, and at least the granularity of the clock (ATTITUDE's 0.1 s) over the span
        assert abs(rate - hz) <= max(0.1 * hz, 2 * 0.1 * hz / span + 0.05), (names[mid], rate, hz)


def test_hold_is_accepted_and_the_rover_is_in_hold_and_stops(pair):
    _off, on = pair
    acts = on.summary["actions"]
    assert [a["result"] for a in acts] == ["ACCEPTED"], acts
    assert acts[0]["action"] == "hold" and not acts[0]["suppressed"]
    assert on.outcome.action == "hold"  # the vehicle's own HEARTBEAT showed HOLD
    assert on.outcome.rest_s is not None and on.outcome.rest_s > on.outcome.action_s
    assert any("Action HOLD accepted" in t.text for t in on.gcs_texts)


def test_violation_without_the_monitor_is_prevented_with_it(pair):
    off, on = pair
    assert off.outcome.first_cte_violation_s is not None  # it does happen without the action
    assert off.summary["actions"] and all(a["suppressed"] for a in off.summary["actions"])
    assert on.outcome.first_cte_violation_s is None, on.outcome
    assert on.outcome.max_abs_cte_m < 5.0


def test_a_command_ardupilot_refuses_comes_back_refused(rover_session):
    """AUTO without a mission: ArduRover answers FAILED and says why; the mode is unchanged."""
    g = rover_session.gcs
    before = g.mode
    n = len(g.texts)
    result = g.command(MavCmd.DO_SET_MODE, (1.0, float(AUTO)))
    assert result is MavResult.FAILED
    g.wait_text("No Mission", sim_s=5)
    assert any("No Mission" in t.text for t in g.texts[n:])
    g.run_for(1.5)
    assert g.mode == before


def test_wait_on_sitl_fails_instead_of_hanging(rover_session):
    g = rover_session.gcs
    with pytest.raises(SitlTimeout):
        g.wait_until(lambda: False, sim_s=0.5, what="never")
    assert math.isfinite(g.sim_s)
