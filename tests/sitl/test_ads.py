"""The lane-keeping ADS through real ArduRover SITL: the rover drives the lake circuit on our
steering estimator in heavy fog (sim/sitl_ads.py), the companion watches it on configs/ads.yaml's
settings (the circuit placed where the rover stands), and a lane departure that happens without
the monitor's HOLD is prevented with it.

One SITL instance serves the module; the pair (warnings only, then the action enabled) drives
the same scenario and seed, so the estimator's errors are the same draws in both.
"""

from __future__ import annotations

import pytest
from _sitl_util import run_unstalled

from companion.scenario import Weather
from sim.ads.scenarios import AdsScenario

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(420)]

# Fog at 90 %, estimator seed SEED: without the monitor the rover leaves the road on the lap.
SCENARIO = AdsScenario(Weather.FOG, 90.0)
SEED = 6
MAX_S = 100.0


@pytest.fixture(scope="module")
def pair(rover_session):
    kw = {"max_s": MAX_S, "runner": rover_session.run_ads}
    off = run_unstalled(rover_session, SCENARIO, SEED, monitor=True, action_enabled=False, **kw)
    on = run_unstalled(rover_session, SCENARIO, SEED, monitor=True, action_enabled=True, **kw)
    return off, on


def test_the_car_leaves_the_road_without_the_action(pair):
    off, _on = pair
    o = off.outcome
    assert o.first_departure_s is not None, o
    assert o.first_cte_violation_s is not None and o.first_cte_violation_s <= o.first_departure_s
    assert o.mean_speed_mps == pytest.approx(10.0, abs=1.5)  # the ADS world's cruise
    # the companion warned and would have acted: its requests were suppressed (--no-action)
    acts = off.summary["actions"]
    assert acts and all(a["suppressed"] for a in acts), acts


def test_the_monitors_hold_keeps_it_on_the_road(pair):
    _off, on = pair
    o = on.outcome
    acts = on.summary["actions"]
    assert [a["result"] for a in acts] == ["ACCEPTED"], acts
    assert acts[0]["action"] == "hold"
    assert o.action == "hold" and o.rest_s is not None  # HOLD on the HEARTBEAT, at rest after
    assert o.first_departure_s is None, o
    assert o.ended_by == "stopped"
    texts = [t.text for t in on.gcs_texts]
    assert any("CTE" in t for t in texts), texts


def test_the_companion_forecasts_from_the_steering_estimate(pair):
    """The ADS model's inputs come off the wire (sa_est from ADS_SA): the companion's cycle log
    has cte forecasts, 1 s steps over 3 s, in both runs, and no schema refusal."""
    import json

    for r in pair:
        n = 0
        with open(r.cycles) as f:
            for line in f:
                fc = json.loads(line).get("forecasts", {}).get("cte")
                if fc:
                    n += 1
        assert n >= 10, (n, r.summary.get("health_issues_seen"))
        assert not any("schema" in h for h in r.summary.get("health_issues_seen", ())), r.summary
