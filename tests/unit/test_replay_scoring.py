"""Scoring rules: violation and warning onsets, hits within one horizon, lead times, F3."""

from __future__ import annotations

import numpy as np
import pytest

from replay.scoring import (
    f_beta,
    score_events,
    score_steps,
    violation_events,
    warning_events,
)

S = 1_000_000_000  # ns per s


def _t(seconds):
    return (np.asarray(seconds, dtype=float) * S).astype(np.int64)


def _score(y_truth, warned, horizon_s=3.0, dt=0.5):
    t = _t(np.arange(len(y_truth)) * dt)
    y = np.asarray(y_truth, float)
    viol, at_start = violation_events("cte", t, y)
    warns = warning_events("cte", t, np.asarray(warned, bool))
    return score_events(viol, at_start, warns, t, y, horizon_s, int(t[0]))


def test_violation_onset_is_first_sample_at_or_above_zero():
    t = _t([0, 1, 2, 3, 4, 5])
    ev, at_start = violation_events("cte", t, np.array([-1, -0.5, 0.0, 0.3, -0.2, -1]))
    assert at_start == 0
    assert [(e.start_ns, e.end_ns) for e in ev] == [(2 * S, 3 * S)]


def test_violations_closer_than_merge_gap_are_one_event():
    t = _t(np.arange(8) * 0.25)
    y = np.array([-1, 0.1, -0.1, 0.1, -1, -1, -1, -1])
    ev, _ = violation_events("cte", t, y, merge_gap_s=1.0)
    assert len(ev) == 1
    ev, _ = violation_events("cte", t, y, merge_gap_s=0.1)
    assert len(ev) == 2


def test_violation_in_progress_at_log_start_is_not_scored():
    sc = _score([0.5, 0.5, -1, -1, -1, -1], [0] * 6)
    assert sc.violations_at_start == 1 and sc.violations == 0 and sc.fn == 0


def test_warning_before_onset_is_a_hit_with_its_lead_time():
    #      t=0    0.5   1.0   1.5   2.0   2.5
    y = [-2, -1.5, -1, -0.5, 0.2, 0.5, -1, -1, -1, -1]
    w = [0, 0, 1, 1, 1, 1, 0, 0, 0, 0]
    sc = _score(y, w)
    assert (sc.tp, sc.fp, sc.fn) == (1, 0, 0)
    assert sc.lead_times_s == (1.0,)
    assert sc.precision == 1.0 and sc.recall == 1.0 and sc.f3 == 1.0


def test_warning_cleared_within_one_horizon_before_onset_still_counts():
    y = [-2] * 6 + [0.3, -1, -1, -1]
    w = [0, 1, 0, 0, 0, 0, 0, 0, 0, 0]  # cleared at 1.0 s, onset at 3.0 s, horizon 3 s
    assert _score(y, w).tp == 1
    assert _score(y, w, horizon_s=1.5).tp == 0


def test_warning_after_onset_does_not_rescue_the_violation():
    y = [-2, -2, 0.5, 0.6, 0.4, -1, -1, -1]
    w = [0, 0, 0, 1, 1, 0, 0, 0]
    sc = _score(y, w)
    assert (sc.tp, sc.fn, sc.fp) == (0, 1, 0)  # late, but not a false alarm either
    assert sc.missed_s == (1.0,)


def test_warning_with_no_violation_within_horizon_is_false():
    y = [-3] * 20
    w = [0, 1, 1, 0] + [0] * 16
    sc = _score(y, w)
    assert (sc.tp, sc.fp, sc.fn) == (0, 1, 0)
    assert sc.false_warnings_s == (0.5,)
    assert sc.precision == 0.0 and sc.recall is None and sc.f3 is None


def test_latest_matching_warning_onset_gives_the_lead_time():
    y = [-2] * 8 + [0.3, -1]
    w = [1, 1, 0, 0, 0, 1, 1, 1, 1, 0]
    sc = _score(y, w)
    assert sc.lead_times_s == (1.5,)  # onset 4.0 s, warning re-raised at 2.5 s


def test_nothing_warned_nothing_violated_is_undefined_not_perfect():
    sc = _score([-3] * 10, [0] * 10)
    assert sc.precision is None and sc.recall is None and sc.f3 is None


def test_f3_weighs_recall_nine_times_precision():
    assert f_beta(0.5, 1.0) == pytest.approx(10 * 0.5 / (9 * 0.5 + 1.0))
    assert f_beta(0.0, 0.0) == 0.0
    assert f_beta(None, 1.0) is None


def test_per_step_scores_compare_tail_with_future_max_over_horizon():
    tt = _t(np.arange(0, 10, 1.0))
    y = np.array([-2, -2, -2, -2, 0.5, -2, -2, -2, -2, -2], float)
    ct = _t([0, 1, 2, 3, 5, 6])
    tail = np.array([-1, 0.1, np.nan, 0.2, -1, 0.3])
    st = score_steps(ct, tail, tt, y, horizon_s=3.0)
    # t=0: window (0,3] no violation, pred no -> tn; t=1: (1,4] has 4 -> tp; t=2 no forecast;
    # t=3: tp; t=5: (5,8] nothing, pred no -> tn; t=6: (6,9] nothing, pred yes -> fp
    assert (st.tp, st.fp, st.fn, st.tn) == (2, 1, 0, 2)
