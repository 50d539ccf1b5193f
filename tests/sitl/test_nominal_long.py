"""Long SITL set (``pytest -m sitl_long tests/sitl``): a nominal taxi run with an honest
estimator (the error model's nominal noise, no lock-on, no heading burst) on the real rover.

Issue 11 saw the he requirement CRITICAL for 85 s on such a run, and nothing in our tests would
have shown it; this one does. Its rule: on a run that never violates anything, neither
requirement may keep the operator warned for long (at most 10 % of the run, no single warning
over 20 s), and nothing may be commanded.
"""

from __future__ import annotations

import json

import pytest
from _sitl_util import run_unstalled

from companion.scenario import CloudCover, PeriodOfDay, Scenario
from sim.perception import PerceptionParams
from sim.world import WorldConfig

pytestmark = [pytest.mark.sitl, pytest.mark.sitl_long, pytest.mark.timeout(900)]

HONEST = WorldConfig(perception=PerceptionParams(enable_failures=False))
CENTRED = Scenario(PeriodOfDay.MORNING, CloudCover.NONE, 0.3, 0.0)


@pytest.fixture(scope="module")
def nominal(rover_session):
    return run_unstalled(
        rover_session, CENTRED, 7, monitor=True, action_enabled=False, max_s=120, world=HONEST
    )


def _warned_s(run, req: str) -> tuple[float, float]:
    """(seconds in WARNING or CRITICAL, longest single stretch) of ``req`` in the cycle log."""
    rows = [json.loads(x) for x in run.cycles.read_text().splitlines() if x.strip()]
    rows = [r for r in rows if r.get("decisions") and req in r["decisions"]]
    total = longest = stretch = 0.0
    for a, b in zip(rows, rows[1:], strict=False):
        dt = (b["t_ns"] - a["t_ns"]) / 1e9
        if a["decisions"][req]["state"] in ("warning", "critical"):
            total += dt
            stretch += dt
            longest = max(longest, stretch)
        else:
            stretch = 0.0
    return total, longest


def test_the_honest_run_is_nominal(nominal):
    o = nominal.outcome
    assert o.first_cte_violation_s is None and o.first_he_violation_s is None, o
    assert o.max_abs_cte_m < 2.5


def test_no_intervention_on_a_nominal_run(nominal):
    assert nominal.summary["actions"] == []


def test_cte_does_not_cry_wolf_on_a_nominal_run(nominal):
    total, longest = _warned_s(nominal, "cte")
    assert longest <= 20.0 and total <= 0.1 * nominal.outcome.duration_s, (total, longest)


@pytest.mark.xfail(
    strict=True,
    reason="issue 11 / engineer h12: the he forecaster alarms for long stretches of honest SITL "
    "runs (ArduRover's EKF yaw reads 1-2 deg off the true yaw, docs/SITL.md)",
)
def test_he_does_not_cry_wolf_on_a_nominal_run(nominal):
    total, longest = _warned_s(nominal, "he")
    assert longest <= 20.0 and total <= 0.1 * nominal.outcome.duration_s, (total, longest)
