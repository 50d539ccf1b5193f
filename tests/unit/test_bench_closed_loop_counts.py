"""The closed-loop headline numbers (bench/closed_loop.py ``summarize``) counted on hand-made
outcomes whose answers are worked out by hand: prevented share, violations before the
forecastable time, warned violations and lead times, nominal hours, false interventions and
false warnings per hour, interventions in total."""

from __future__ import annotations

import math

import pytest

from bench.closed_loop import summarize
from companion.actions import ActionOutcome
from companion.decisions import Requirement
from companion.scenario import CloudCover, PeriodOfDay, Scenario
from harness.sim_driver import AlertRecord, ClosedLoopRun
from mavlink_io.profiles import StopAction

_SC = Scenario(PeriodOfDay.MORNING, CloudCover.NONE, 0.5, 0.01)


def _run(duration_s, cte_v=None, alerts=(), requests=()):
    """A warnings-only run: ``alerts`` (t_s, kind) of cte, action requests at ``requests`` s."""
    outs = tuple(
        ActionOutcome(int(t * 1e9), Requirement.CTE, StopAction.HOLD, None, None, 0, None, True, "")
        for t in requests
    )
    recs = tuple(AlertRecord(t, 4, kind, "cte", "") for t, kind in alerts)
    viol = ((cte_v, duration_s),) if cte_v is not None else ()
    return ClosedLoopRun(
        0, _SC, "ardupilot-rover", False, duration_s, cte_v, None, 0.0, 0.0, recs, outs,
        None, None, None, 10, (1.0,), viol, (),
    )  # fmt: skip


class _On:
    """The enabled arm's outcome: only its first violations matter."""

    def __init__(self, cte_v):
        self.first_cte_violation_s, self.first_he_violation_s = cte_v, None

    def first_violation_s(self, req):
        return self.first_cte_violation_s if req is Requirement.CTE else None


W, C, X = "predicted_violation", "escalation", "clear"
ROWS = [
    # A: warned at 45 (escalated at 47 with a HOLD), violation at 50 in the disabled arm, none
    #    in the enabled arm: prevented, lead 5 s (the onset of the active warning), not early.
    (1, _run(120.0, 50.0, [(45.0, W), (47.0, C)], [47.0]), _On(None)),
    # B: warned at 58 but cleared at 59: no warning active at the violation (60); the HOLD at
    #    58 came too late (the enabled arm still violates at 61).
    (2, _run(120.0, 60.0, [(58.0, W), (59.0, X)], [58.0]), _On(61.0)),
    # C: violation at 5 s, before the forecastable 10 s: counted apart, not preventable.
    (3, _run(120.0, 5.0), None),
    # G: warned at 190 (lead 10 s), no action: not prevented.
    (4, _run(300.0, 200.0, [(190.0, W)]), None),
    # F: violation at 100 s, never warned, no action.
    (5, _run(300.0, 100.0), None),
    # D: nominal, 30 min, one warning episode (WARNING then CRITICAL) and one intervention.
    (6, _run(1800.0, None, [(300.0, W), (301.0, C), (320.0, X)], [301.0]), None),
    # E: nominal, 30 min, two warning episodes, no intervention.
    (7, _run(1800.0, None, [(100.0, W), (110.0, X), (900.0, W), (905.0, X)]), None),
]


@pytest.fixture(scope="module")
def out():
    return summarize(ROWS, {"cte": 5.0, "he": 3.0}, min_forecastable_s=10.0)


def test_prevented_share_counts_only_preventable_violations(out):
    c = out["cte"]
    assert c["violations_before_forecastable"] == 1  # C
    assert c["violations_preventable"] == 4  # A, B, G, F
    assert c["prevented"] == 1 and c["share_prevented"] == 0.25  # A
    lo, hi = c["share_prevented_ci95"]
    assert lo < 0.25 < hi
    assert c["prevented_early"] == 0 and c["share_prevented_within_10s"] == 0.25


def test_lead_time_is_from_the_onset_of_the_warning_active_at_the_violation(out):
    c = out["cte"]
    assert c["warned_before_violation"] == 2  # A (45 -> 50) and G (190 -> 200); B was cleared
    assert c["median_lead_time_s"] == 7.5 and c["min_lead_time_s"] == 5.0


def test_nominal_hours_false_interventions_and_warnings_per_hour(out):
    n = out["nominal"]
    assert n["scenarios"] == 2 and n["taxi_hours"] == 1.0  # D and E, 30 min each
    assert n["false_interventions"] == 1 and n["false_interventions_per_hour"] == 1.0
    assert n["false_warnings"] == 3 and n["false_warnings_per_hour"] == 3.0  # D 1, E 2
    assert n["scenarios_with_false_intervention"] == 1
    assert n["false_interventions_by_requirement"] == {"cte": 1}
    assert out["interventions_total"] == 3  # A, B, D


def test_a_requirement_without_violations_has_no_share(out):
    h = out["he"]
    assert h["violations_preventable"] == 0 and h["share_prevented"] is None
    assert h["median_lead_time_s"] is None


def test_an_early_stop_is_prevented_but_not_within_10s():
    """A prevented violation whose first request came more than 10 s before it."""
    rows = [(1, _run(120.0, 50.0, [(30.0, W)], [30.0]), _On(None))]
    c = summarize(rows, {"cte": 5.0}, 10.0)["cte"]
    assert c["prevented"] == 1 and c["prevented_early"] == 1
    assert c["share_prevented"] == 1.0 and c["share_prevented_within_10s"] == 0.0
    assert math.isclose(c["median_lead_time_s"], 20.0)


def test_nominal_runs_are_grouped_by_their_closest_approach_to_the_limit():
    """Rule: ``nominal.by_closest_approach`` puts each nominal run in the band of its largest
    true |cte| (lower edge inclusive), with its cte warning episodes and action requests;
    violating runs are not in it."""
    import dataclasses

    def at(run, max_cte):
        return dataclasses.replace(run, max_abs_cte_m=max_cte)

    rows = [
        (1, at(_run(360.0), 2.0), None),  # far inside: no alarm
        (2, at(_run(360.0, None, [(10.0, W), (20.0, X), (40.0, W)]), 4.5), None),  # edge: 4.5
        (3, at(_run(720.0, None, [(10.0, W), (12.0, C)], [12.0, 30.0]), 4.95), None),
        (4, at(_run(120.0, 50.0, [(45.0, W)], [47.0]), 6.0), _On(None)),  # violates: left out
    ]
    bands = summarize(rows, {"cte": 5.0}, 10.0)["nominal"]["by_closest_approach"]
    assert [b["max_abs_cte_m"] for b in bands] == [
        [0.0, 3.5], [3.5, 4.0], [4.0, 4.5], [4.5, 4.8], [4.8, None]
    ]  # fmt: skip
    assert [b["runs"] for b in bands] == [1, 0, 0, 1, 1]
    assert [b["taxi_hours"] for b in bands] == [0.1, 0.0, 0.0, 0.1, 0.2]
    assert [b["cte_warnings"] for b in bands] == [0, 0, 0, 2, 1]
    assert [b["runs_warned_cte"] for b in bands] == [0, 0, 0, 1, 1]
    assert [b["requests"] for b in bands] == [0, 0, 0, 0, 2]
    assert [b["runs_with_request"] for b in bands] == [0, 0, 0, 0, 1]
