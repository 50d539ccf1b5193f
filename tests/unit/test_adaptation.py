"""Online adaptation of the decision threshold (companion/adaptation.py): conformal quantile
tracking's long-run miss rate, its bounded step, interruptions, restore and reset."""

import math

import numpy as np
import pytest

from companion.adaptation import QuantileTracker, TrackerState

S = 1_000_000_000  # ns


def _drive(tr: QuantileTracker, ys, tail_fn, t0=0):
    """One cycle per second: observe y(t), then issue the forecast made at t."""
    for i, y in enumerate(ys):
        t = t0 + i * S
        tr.observe(t, float(y))
        tr.issued(t, tr.adapt(np.asarray(tail_fn(i), np.float64)))


def test_measure_only_counts_misses_of_each_elapsed_step():
    tr = QuantileTracker(h=2, dt_s=1.0, q=0.9, step=0.0, bound=0.0)
    # forecasts always 0.5 for both steps; y crosses 0.5 at t = 3 only
    _drive(tr, [0, 0, 0, 1, 0, 0], lambda i: [0.5, 0.5])
    s = tr.state()
    # forecasts at t = 0..5; steps elapsed by t = 5: (0,1),(0,2),(1,2),(1,3),(2,3),(2,4),(3,4),(3,5),(4,5)
    assert s.updates == 9
    assert s.misses == 2  # y(3) = 1 > 0.5, scored for the forecasts of t = 1 (j 2) and t = 2 (j 1)
    assert s.offsets == (0.0, 0.0) and s.coverage == pytest.approx(7 / 9)


def test_long_run_miss_rate_tracks_alpha_for_any_sequence():
    """Rule (Angelopoulos et al. 2023, Prop. 1): scores within [-B, B] and offsets inside the
    clip, after T updates |miss rate - alpha| <= (B + step) / (step T), whatever the data."""
    rng = np.random.default_rng(0)
    ys = np.r_[rng.normal(0, 1, 1500), rng.normal(2, 3, 1500)]  # shifts half-way
    big = float(np.abs(ys).max())  # B: the forecast is 0, so |score| = |y| <= B
    for step in (0.05, 0.5):
        tr = QuantileTracker(h=1, dt_s=1.0, q=0.9, step=step, bound=10 * big)
        _drive(tr, ys, lambda i: [0.0])  # a forecaster that knows nothing
        s = tr.state()
        assert not s.saturated
        gap = abs(s.misses / s.updates - 0.1)
        assert gap <= (big + step) / (step * s.updates), step
    assert gap < 0.02  # the larger step follows the shift within 2 points


def test_each_update_moves_an_offset_by_at_most_the_step_and_never_past_the_bound():
    tr = QuantileTracker(h=3, dt_s=1.0, q=0.995, step=0.2, bound=0.5)
    prev = np.zeros(3)
    for i in range(60):
        tr.observe(i * S, 10.0)  # far above every forecast: always a miss
        tr.issued(i * S, tr.adapt(np.zeros(3)))
        assert np.all(np.abs(tr.offsets - prev) <= 3 * 0.2 + 1e-12)  # <= one update per step
        prev = tr.offsets.copy()
    assert np.allclose(tr.offsets, 0.5) and tr.state().saturated


def test_a_gap_or_a_break_drops_the_pending_forecasts_unscored():
    tr = QuantileTracker(h=2, dt_s=1.0, q=0.9, step=0.1, bound=1.0)
    tr.observe(0, 0.0)
    tr.issued(0, np.array([-1.0, -1.0]))
    tr.observe(3 * S, 5.0)  # 3 s later: more than 2 dt, no bracket
    assert tr.updates == 0
    tr.issued(3 * S, np.array([-1.0, -1.0]))
    tr.break_run()  # e.g. the taxi run ended
    tr.observe(4 * S, 5.0)
    assert tr.updates == 0
    tr.observe(5 * S, float("nan"))  # an invalid metric also breaks the series
    assert tr.updates == 0


def test_interpolates_the_realised_metric_between_bracketing_cycles():
    tr = QuantileTracker(h=1, dt_s=1.0, q=0.5, step=0.0, bound=0.0)
    tr.observe(0, 0.0)
    tr.issued(0, np.array([0.49]))
    tr.observe(int(0.6 * S), 0.0)
    tr.observe(int(1.4 * S), 1.0)  # y(1 s) = 0.5 by interpolation > 0.49: a miss
    assert (tr.updates, tr.misses) == (1, 1)


def test_restore_continues_and_reset_forgets():
    tr = QuantileTracker(h=2, dt_s=1.0, q=0.95, step=0.1, bound=1.0)
    s = TrackerState(0.95, 0.1, 1.0, (0.3, -0.2), 40, 3)
    tr.restore(s)
    assert tr.state() == s
    with pytest.raises(ValueError, match="q=0.9"):
        tr.restore(TrackerState(0.9, 0.1, 1.0, (0.0, 0.0), 0, 0))
    tr.reset()
    assert tr.state().offsets == (0.0, 0.0) and tr.state().updates == 0
    assert math.isnan(tr.state().coverage)


def test_state_file_round_trip_and_refusals(tmp_path):
    from companion.adaptation_store import load_states, save_states, state_path
    from companion.decisions import Requirement
    from companion.errors import CompanionError

    p = state_path(tmp_path / "run.jsonl")
    assert p.name == "run.adaptation.json"
    ids = {Requirement.CTE: "tft/y_cte_m/h5/w1", Requirement.HE: "tft/y_he_deg/h2/w2"}
    assert load_states(p, ids) == {}  # no file yet: nothing to continue
    st = TrackerState(0.995, 0.05, 0.5, (0.1, 0.0, -0.05), 120, 2)
    save_states(p, ((Requirement.CTE, st),), ids)
    assert load_states(p, ids) == {Requirement.CTE: st}
    with pytest.raises(CompanionError, match="learnt with model .*--reset-adaptation"):
        load_states(p, {Requirement.CTE: "tft/y_cte_m/h5/wOTHER"})
    p.write_text("{not json")
    with pytest.raises(CompanionError, match="unreadable"):
        load_states(p, ids)


def test_live_start_continues_resets_or_refuses_the_persisted_state(tmp_path):
    import argparse

    from companion.adaptation_store import state_path
    from companion.commands import _persist_adaptation
    from companion.config import config_from_dict
    from companion.core import MonitorCore
    from companion.decisions import Requirement
    from companion.errors import CompanionError
    from companion.testing_forecaster import trend_forecasters

    cfg = config_from_dict({"policy": {"adapt_step": 0.1, "adapt_bound": 1.0}})
    fc = {Requirement(k): v for k, v in trend_forecasters().items()}
    log = tmp_path / "run.jsonl"

    def start(reset=False):
        core = MonitorCore(cfg, fc, lambda: 0)
        save = _persist_adaptation(core, fc, log, argparse.Namespace(live_reset_adaptation=reset))
        return core, save

    core, save = start()
    core._slots[0].tracker.offsets[:] = 0.4  # as if learnt
    save()
    again, _ = start()
    assert again.adaptation_states()[0][1].offsets[0] == pytest.approx(0.4)
    fresh, _ = start(reset=True)
    assert fresh.adaptation_states()[0][1].offsets[0] == 0.0
    state_path(log).write_text("garbage")
    with pytest.raises(CompanionError, match="--reset-adaptation"):
        start()
    start(reset=True)  # a bad file does not stop a reset
