"""Alert policy: debounce, hysteresis, cooldown, escalation, texts."""

from __future__ import annotations

import numpy as np

from companion.config import PolicyConfig
from companion.decisions import (
    AlertKind,
    Forecast,
    Metric,
    PolicyState,
    Requirement,
    Severity,
)
from companion.policy import RequirementPolicy

LEVELS = (0.005, 0.025, 0.05, 0.5, 0.95, 0.975, 0.995)
NS = 10**8  # 10 Hz cycles


def _fc(tail: list[float], req=Requirement.CTE, t=0) -> Forecast:
    tail_a = np.asarray(tail, dtype=float)
    q = np.repeat(tail_a[:, None], len(LEVELS), axis=1) - np.linspace(1, 0, len(LEVELS))[None, :]
    hit = np.flatnonzero(tail_a >= 0)
    return Forecast(
        req,
        t,
        1.0,
        LEVELS,
        q,
        0.995,
        q[:, -1],
        float(tail_a.max()),
        bool(hit.size),
        float(hit[0] + 1) if hit.size else None,
        0,
    )


def _m(y=-3.0, req=Requirement.CTE) -> Metric:
    return Metric(req, y + 5.0, y + 5.0, 5.0, y)


BREACH = [-1.0, -0.2, 0.8]  # breach in 3 s
SAFE = [-2.0, -2.0, -2.0]


def _drive(p, tails, y=-3.0, t0=0):
    alerts, actions, decisions = [], [], []
    for i, tail in enumerate(tails):
        t = t0 + i * NS
        d, a, act = p.step(t, None if tail is None else _fc(tail, t=t), _m(y), None)
        alerts += a
        actions += act
        decisions.append(d)
    return alerts, actions, decisions


def _policy(**kw) -> RequirementPolicy:
    """The timing rules alone unless a test names the intervention gate (default: q0.95 in 2 s)."""
    kw.setdefault("intervene_quantile", 0.0)
    kw.setdefault("intervene_within_s", 0.0)
    return RequirementPolicy(Requirement.CTE, PolicyConfig(**kw), act=True)


def test_single_predicted_cycle_is_debounced():
    alerts, _, _ = _drive(_policy(debounce_cycles=2), [BREACH, SAFE, BREACH, SAFE])
    assert alerts == []


def test_warning_after_debounce_cycles_says_what_when_how_sure():
    alerts, _, d = _drive(_policy(debounce_cycles=3), [BREACH] * 3)
    assert [a.severity for a in alerts] == [Severity.WARNING]
    assert alerts[0].text == "CTE breach in 3s q99.5 +0.8m"
    assert alerts[0].t_ns == 2 * NS and d[-1].state is PolicyState.WARNING


def test_he_warning_is_in_degrees():
    p = RequirementPolicy(Requirement.HE, PolicyConfig(debounce_cycles=1), act=True)
    _, a, _ = p.step(0, _fc(BREACH, Requirement.HE), _m(req=Requirement.HE), None)
    assert a[0].text == "HE breach in 3s q99.5 +0.8deg"


def test_clear_needs_hysteresis_cycles_below_zero():
    p = _policy(debounce_cycles=1, hysteresis_cycles=4, escalate=False)
    alerts, _, _ = _drive(p, [BREACH, SAFE, SAFE, SAFE, BREACH, SAFE, SAFE, SAFE])
    assert [a.kind for a in alerts] == [AlertKind.PREDICTED_VIOLATION]  # 3 clear cycles: not yet
    alerts, _, _ = _drive(p, [SAFE], t0=8 * NS)
    assert [a.kind for a in alerts] == [AlertKind.CLEAR] and alerts[0].severity is Severity.INFO
    assert alerts[0].text == "CTE clear q99.5 -2.0m"
    assert p.state is PolicyState.NOMINAL


def test_cooldown_suppresses_repeated_warnings_and_their_clears():
    p = _policy(debounce_cycles=1, hysteresis_cycles=1, cooldown_s=10.0, escalate=False)
    seq = [BREACH, SAFE] * 5  # flapping every cycle for 1 s
    alerts, _, _ = _drive(p, seq)
    assert [a.kind for a in alerts] == [AlertKind.PREDICTED_VIOLATION, AlertKind.CLEAR]
    assert p.suppressed == 4
    alerts, _, _ = _drive(p, [BREACH], t0=11 * 10**9)  # after the cooldown: warned again
    assert [a.kind for a in alerts] == [AlertKind.PREDICTED_VIOLATION]


def test_persisting_prediction_escalates_once_with_an_action():
    p = _policy(debounce_cycles=1, escalate_after_s=0.5, escalate_within_s=0.0)
    alerts, actions, d = _drive(p, [BREACH] * 20)
    assert [a.severity for a in alerts] == [Severity.WARNING, Severity.CRITICAL]
    assert alerts[1].t_ns == 5 * NS and alerts[1].text.endswith("persists")
    assert len(actions) == 1 and actions[0].requirement is Requirement.CTE
    assert d[-1].state is PolicyState.CRITICAL


def test_imminent_breach_escalates_at_once_in_one_message():
    p = _policy(debounce_cycles=2, escalate_within_s=1.0)
    alerts, actions, _ = _drive(p, [[0.5, 1.0, 1.5]] * 2)
    assert [a.severity for a in alerts] == [Severity.CRITICAL]
    assert alerts[0].text == "CTE CRIT in 1s q99.5 +1.5m imminent"
    assert len(actions) == 1


def test_actual_violation_while_warned_escalates():
    p = _policy(debounce_cycles=1, escalate_after_s=100.0, escalate_within_s=0.0)
    _drive(p, [BREACH])
    alerts, actions, _ = _drive(p, [BREACH], y=0.3, t0=NS)
    assert alerts[0].text.endswith("violated") and actions


def test_warn_only_escalates_without_action():
    p = RequirementPolicy(
        Requirement.CTE,
        PolicyConfig(debounce_cycles=1, escalate_within_s=5.0, intervene_quantile=0.0),
        act=False,
    )
    alerts, actions, _ = _drive(p, [BREACH])
    assert alerts[0].severity is Severity.CRITICAL and actions == []


def test_missing_forecasts_neither_confirm_nor_clear():
    p = _policy(debounce_cycles=2, hysteresis_cycles=2, escalate=False)
    alerts, _, d = _drive(p, [BREACH, None, BREACH])  # the gap resets the debounce
    assert alerts == [] and d[1].state is PolicyState.IDLE
    alerts, _, _ = _drive(p, [BREACH, None, None, SAFE], t0=10 * NS)
    assert [a.kind for a in alerts] == [AlertKind.PREDICTED_VIOLATION]
    assert p.state is PolicyState.WARNING  # one clear cycle only


def test_episode_end_clears_an_active_warning():
    p = _policy(debounce_cycles=1, escalate=False)
    _drive(p, [BREACH])
    a = p.end_episode(NS)
    assert [x.text for x in a] == ["CTE clear: run ended"] and p.state is PolicyState.NOMINAL
    assert p.end_episode(2 * NS) == ()


def test_alert_texts_fit_one_statustext():
    p = _policy(debounce_cycles=1, escalate_within_s=5.0)
    alerts, _, _ = _drive(p, [[-10.0, -0.1, 123.4]])
    assert all(len(a.text) <= 50 for a in alerts)


WEAK = [-1.0, -0.2, 0.1]  # q99.5 breaches, the median (0.1 - 0.5) does not


def test_intervention_waits_for_the_lower_quantile_while_the_warning_does_not():
    p = _policy(debounce_cycles=1, escalate_after_s=0.0, intervene_quantile=0.5)
    alerts, actions, _ = _drive(p, [WEAK] * 20)
    assert [a.severity for a in alerts] == [Severity.WARNING] and actions == []


def test_intervention_needs_intervene_cycles_of_agreement():
    p = _policy(debounce_cycles=1, escalate_after_s=0.0, intervene_quantile=0.5, intervene_cycles=3)
    alerts, actions, _ = _drive(p, [BREACH, BREACH, WEAK, BREACH, BREACH, BREACH])
    assert [a.severity for a in alerts] == [Severity.WARNING, Severity.CRITICAL]
    assert alerts[1].t_ns == 5 * NS and len(actions) == 1


def test_actual_violation_escalates_despite_the_intervention_gate():
    p = _policy(debounce_cycles=1, intervene_quantile=0.5, intervene_cycles=5)
    _drive(p, [WEAK])
    _, a, act = p.step(NS, _fc(WEAK, t=NS), _m(0.2), None)
    assert a[0].severity is Severity.CRITICAL and "violated" in a[0].text and len(act) == 1


def test_intervention_margin_waits_until_the_metric_is_near_the_threshold():
    p = _policy(debounce_cycles=1, escalate_after_s=0.0, intervene_margin=1.0)
    _, actions, _ = _drive(p, [BREACH] * 5, y=-3.0)
    assert actions == []
    _, act = p.step(5 * NS, _fc(BREACH, t=5 * NS), _m(-0.5), None)[1:]
    assert len(act) == 1


def test_default_intervention_needs_the_q95_breach_within_2s():
    p = RequirementPolicy(Requirement.CTE, PolicyConfig(debounce_cycles=1), act=True)
    # q95 column = tail - 1/3: BREACH's q95 breaches at 3 s (late), the last one's at 2 s
    alerts, actions, _ = _drive(p, [BREACH] * 15)  # persists 1.4 s, the gate holds the action
    assert [a.severity for a in alerts] == [Severity.WARNING] and actions == []
    _, act = p.step(15 * NS, _fc([-1.0, 0.5, 0.9], t=15 * NS), _m(), None)[1:]
    assert len(act) == 1


def _adapted(tail: list[float], offsets: list[float], t=0) -> Forecast:
    """``_fc(tail)`` whose decision column (q0.995) carries online-adaptation ``offsets``."""
    f = _fc(tail, t=t)
    adapted = f.tail + np.asarray(offsets)
    hit = np.flatnonzero(adapted >= 0)
    ttb = float(hit[0] + 1) if hit.size else None
    return Forecast(
        f.requirement, t, f.dt_s, f.levels, f.quantiles, f.q, adapted, float(adapted.max()),
        bool(hit.size), ttb, 0,
    )  # fmt: skip


def test_the_intervention_quantile_carries_the_adaptation_offsets():
    # Rule: where online adaptation has learnt that this world runs above the model (the
    # decision column shifted up), the intervention quantile's path is shifted by the same
    # offsets, so the stop comes as much earlier as the warning does (SITL: the raw q0.95
    # was overconfident and the HOLD came too late for the coast).
    cfg = PolicyConfig(
        debounce_cycles=1, escalate_after_s=0.0, intervene_quantile=0.5, intervene_within_s=0.0
    )
    p = RequirementPolicy(Requirement.CTE, cfg, act=True)
    _, actions, _ = _drive(p, [WEAK] * 5)  # the raw median (WEAK - 0.5) never breaches
    assert actions == []
    p = RequirementPolicy(Requirement.CTE, cfg, act=True)
    _, act = p.step(0, _adapted(WEAK, [0.0, 0.0, 0.5]), _m(), None)[1:]
    assert len(act) == 1  # median + 0.5 at 3 s: 0.1 - 0.5 + 0.5 >= 0
    p = RequirementPolicy(Requirement.CTE, cfg, act=True)
    _, act = p.step(0, _adapted(WEAK, [0.0, 0.0, 0.3]), _m(), None)[1:]
    assert act == ()  # offsets too small to reach the threshold: still held back


def test_debounce_that_does_not_hold_the_action_acts_when_undebounced_would():
    """debounce_holds_action False: the action comes in the cycle it would with no debounce
    (a stop the gate says is due is not held back), while a warning no action follows within
    the debounce is still held back."""
    rule = dict(escalate_after_s=0.0, intervene_quantile=0.5)
    free = _policy(debounce_cycles=2, debounce_holds_action=False, **rule)
    plain = _policy(debounce_cycles=1, **rule)
    held = _policy(debounce_cycles=2, **rule)
    due = [BREACH, SAFE, BREACH, BREACH]  # the median breaches in 3 s: due at once (no gate time)
    a_free, act_free, _ = _drive(free, due)
    a_plain, act_plain, _ = _drive(plain, due)
    _, act_held, _ = _drive(held, due)
    assert [x.t_ns for x in act_free] == [x.t_ns for x in act_plain] == [0]
    assert a_free[0].severity is Severity.CRITICAL
    assert [x.t_ns for x in act_held] == [3 * NS]  # the debounce held it two cycles
    # not due (the median does not breach): the WARNING waits for the debounce
    weak = _policy(debounce_cycles=2, debounce_holds_action=False, **rule)
    alerts, actions, _ = _drive(weak, [WEAK, SAFE, WEAK, WEAK])
    assert [(a.severity, a.t_ns) for a in alerts] == [(Severity.WARNING, 3 * NS)]
    assert actions == []


def test_debounce_that_does_not_hold_the_action_warn_only_still_debounces():
    p = RequirementPolicy(
        Requirement.HE,
        PolicyConfig(debounce_cycles=2, debounce_holds_action=False, escalate_after_s=0.0),
        act=False,
    )
    alerts, _, _ = _drive(p, [BREACH, SAFE])
    assert alerts == []
