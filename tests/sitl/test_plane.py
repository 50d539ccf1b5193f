"""ArduPlane SITL (``plane-steering``, taxiing in FBWA) with the companion: its default action,
MANUAL, is accepted, the aircraft is in MANUAL and the simulated pilot keeps it inside the
limit it crosses without the monitor; a disarm, which ArduPlane refuses while it rolls, is
reported as refused (FAILED), never as accepted.
"""

from __future__ import annotations

import pytest
from _sitl_util import run_unstalled

from sim.sitl_session import bench_scenarios

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(420)]

SEED0, N, INDEX = 5000, 60, 4  # world seed 5004: the estimator slides onto a parallel line
MANUAL, FBWA = 0, 5


@pytest.fixture(scope="module")
def runs(plane_session):
    """Warnings-only, MANUAL (the default), and disarm runs of the violating scenario."""
    sc = bench_scenarios(N, SEED0, 4.0)[INDEX]
    seed = SEED0 + INDEX
    off = run_unstalled(plane_session, sc, seed, monitor=True, action_enabled=False, max_s=50)
    on = run_unstalled(plane_session, sc, seed, monitor=True, action_enabled=True, max_s=50)
    disarm = run_unstalled(plane_session, sc, seed, monitor=True, action="disarm", max_s=45)
    return off, on, disarm


def test_manual_is_accepted_and_the_aircraft_is_in_manual(runs):
    _off, on, _d = runs
    assert on.companion_heartbeat == (18, 8) and on.companion_component == 191
    acts = on.summary["actions"]
    assert [(a["action"], a["result"]) for a in acts] == [("manual", "ACCEPTED")], acts
    assert on.outcome.action == "manual"  # the aircraft's HEARTBEAT showed MANUAL
    assert on.outcome.pilot_s is not None and on.outcome.pilot_s > on.outcome.action_s


def test_violation_without_the_monitor_is_prevented_by_the_pilot_it_hands_over_to(runs):
    off, on, _d = runs
    assert off.outcome.first_cte_violation_s is not None
    assert on.outcome.first_cte_violation_s is None, on.outcome
    assert on.outcome.max_abs_cte_m < 5.0


def test_a_disarm_arduplane_refuses_is_reported_refused_not_accepted(runs):
    *_, d = runs
    acts = d.summary["actions"]
    assert acts and acts[0]["action"] == "disarm"
    assert acts[0]["result"] == "FAILED", acts  # MAV_RESULT_FAILED: it thinks it is flying
    assert d.outcome.action is None  # still armed, still in FBWA: nothing happened
    texts = [t.text for t in d.gcs_texts]
    assert any("Action DISARM failed: FAILED" in t for t in texts), texts
    assert not any("Action DISARM accepted" in t for t in texts)
    assert "DISARM FAILED" in d.companion_output  # the operator's console says so too
