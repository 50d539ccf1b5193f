"""bench/oracle_bound.py: the full-state oracle's forks, risks and frontier counting."""

from __future__ import annotations

import numpy as np
import pytest

from bench.oracle_bound import (
    OracleRun,
    action_onsets,
    first_action_s,
    forget_parts,
    forget_state,
    fork,
    frontier,
    main,
    violation_risk,
)
from companion.scenario import CloudCover, PeriodOfDay, Scenario
from sim.perception import PerceptionParams, PerceptionState
from sim.world import TaxiWorld, WorldConfig


def _scenario(cte=1.0, he_deg=0.0):
    return Scenario(PeriodOfDay.MORNING, CloudCover.NONE, cte, np.radians(he_deg))


def test_fork_of_a_noiseless_world_continues_the_same_trajectory():
    """Rule: a fork copies the whole state; with a perfect estimator (no randomness left) every
    copy follows the original step for step, bit for bit."""
    cfg = WorldConfig(perception=PerceptionParams(perfect=True))
    w = TaxiWorld([_scenario(2.0, 3.0)], seed=3, config=cfg)
    for _ in range(137):  # off a control tick, mid-manoeuvre
        w.step()
    f = fork(w, 3, seed=99)
    for _ in range(400):
        w.step()
        f.step()
        assert np.array_equal(f.cte_m, np.repeat(w.cte_m, 3))
        assert np.array_equal(f.he_rad, np.repeat(w.he_rad, 3))
        assert np.array_equal(f.done, np.repeat(w.done, 3))


def test_forks_start_equal_and_draw_their_own_futures():
    """Rule: the forks share the present (state and hidden estimator errors) and differ only in
    future noise, deterministically in the fork seed."""
    w = TaxiWorld([_scenario(-3.0)], seed=3)
    for _ in range(140):
        w.step()
    a, b = fork(w, 4, seed=7), fork(w, 4, seed=7)
    assert np.all(a.cte_m == w.cte_m[0])
    np.testing.assert_array_equal(
        a.perception.state.ou_slow, np.repeat(w.perception.state.ou_slow, 4, 0)
    )
    for _ in range(200):
        a.step()
        b.step()
    np.testing.assert_array_equal(a.cte_m, b.cte_m)
    assert len(np.unique(a.cte_m)) == 4


def test_risk_is_one_past_the_limit_and_zero_on_a_noiseless_centerline():
    """Rule: p counts forks reaching |cte| >= 5 m within the horizon."""
    past = TaxiWorld([_scenario(5.2)], seed=1)
    assert violation_risk(past, 8, 5, 2.0, None) == 1.0
    cfg = WorldConfig(perception=PerceptionParams(perfect=True))
    calm = TaxiWorld([_scenario(0.0)], seed=1, config=cfg)
    assert violation_risk(calm, 8, 5, 5.0, None) == 0.0


def _run(seed, ticks, cte_v=None, duration=3600.0):
    return OracleRun(seed, duration, cte_v, None, 4.0, tuple(ticks))


def test_frontier_counts_onsets_on_nominal_runs_and_prevention_from_outcomes():
    """Rule: a false intervention is each onset of p_wait >= p* in a nominal run (ticks one
    period apart are one onset); a violation is prevented when the enabled arm, started at the
    first such tick, never violates."""
    nominal = _run(1, [(20.0, 3.0, 0.3, 0.5), (21.0, 3.5, 0.6, 0.9), (30.0, 3.0, 0.3, 0.2)])
    viol = _run(2, [(40.0, 4.0, 0.2, 1.0), (41.0, 4.5, 0.8, 1.0)], cte_v=43.0)
    early = _run(3, [], cte_v=5.0)  # before the forecastable time: not counted
    assert action_onsets(nominal, 0.25) == 2
    assert action_onsets(nominal, 0.5) == 1
    assert first_action_s(viol, 0.5) == 41.0
    outcomes = {(2, 0.25): None, (2, 0.5): 44.0}  # acting at 40 s prevents, at 41 s does not
    rows = frontier([nominal, viol, early], outcomes, (0.25, 0.5, 0.9), 10.0)
    by_p = {r["p_star"]: r for r in rows}
    assert by_p[0.25]["false_interventions"] == 2
    assert by_p[0.25]["false_interventions_per_hour"] == 2.0
    assert by_p[0.25]["prevented"] == 1 and by_p[0.25]["violations_preventable"] == 1
    assert by_p[0.5]["prevented"] == 0 and by_p[0.5]["false_interventions"] == 1
    assert by_p[0.9]["prevented"] == 0 and by_p[0.9]["runs_with_false_intervention"] == 0


@pytest.mark.parametrize("bad", ["0", "x", "1.5"])
def test_cli_refuses_bad_thresholds(bad, capsys):
    """Rule: thresholds are probabilities in (0, 1]; anything else is a usage error."""
    from bench.oracle_bound import main

    with pytest.raises(SystemExit) as e:
        main(["--thresholds", bad, "--scenarios", "1"])
    assert e.value.code == 2
    assert "--thresholds" in capsys.readouterr().err


def test_scan_steps_the_warnings_only_arm_as_world_outcome_does():
    """Rule: the oracle's runs are the closed loop's (same world, same stepping): first
    violations, maximum |cte| and duration equal harness.sim_driver.world_outcome's with no
    action (a gate no tick reaches: nothing is rolled out)."""
    from bench.closed_loop import scenarios_for
    from bench.oracle_bound import scan
    from harness.sim_driver import world_outcome

    sc = scenarios_for(4, 11000, 4.0)
    for i in range(2):
        run = scan(11000 + i, sc[i], rollouts=2, gate_m=1e9)
        fc_v, fh_v, max_c, dur = world_outcome(11000 + i, sc[i], None, None)
        assert (run.cte_violation_s, run.he_violation_s) == (fc_v, fh_v)
        assert run.max_abs_cte_m == max_c and run.duration_s == dur
        assert run.ticks == ()


def _state(k, ou_slow, slow_smooth, offset=0.0, target=0.0, locked=False):
    return PerceptionState(
        ou_slow=np.tile(ou_slow, (k, 1)).astype(float),
        ou_fast=np.full((k, 2), 2.5),
        slow_smooth=np.tile(slow_smooth, (k, 1)).astype(float),
        lock_target_m=np.full(k, target),
        lock_offset_m=np.full(k, offset),
        lock_ramp_mps=np.full(k, 0.2),
        burst_rad=np.zeros(k),
        locked=np.full(k, locked),
        lock_count=np.full(k, int(locked)),
        burst_count=np.zeros(k, np.int64),
    )


def test_forgetting_the_drift_keeps_the_level_and_draws_the_ou_from_its_conditional_law():
    """Rule: ``drift`` redraws the OU process under the low-pass from N(low-passed value,
    tau_smooth / (tau_slow + tau_smooth)) per component and leaves everything else. Tolerance:
    5 standard errors of k = 40,000 draws (mean: sd / sqrt(k); variance: var sqrt(2 / k))."""
    k = 40_000
    tau_slow, tau_smooth = PerceptionParams().tau_slow_s, PerceptionParams().tau_smooth_s
    st = _state(k, [3.0, -3.0], [0.7, -0.3])
    forget_state(st, np.random.default_rng(1), ("drift",), PerceptionParams())
    var = tau_smooth / (tau_slow + tau_smooth)
    np.testing.assert_array_equal(st.slow_smooth, np.tile([0.7, -0.3], (k, 1)))
    d = st.ou_slow - st.slow_smooth
    assert np.all(np.abs(d.mean(0)) < 5 * np.sqrt(var / k))
    assert np.all(np.abs(d.var(0) - var) < 5 * var * np.sqrt(2 / k))
    assert np.all(st.ou_fast == 2.5) and np.all(st.lock_target_m == 0.0)


def test_forgetting_the_fast_noise_draws_it_from_its_stationary_law():
    """Rule: ``fast`` redraws the 0.4 s OU from N(0, 1); the slow state stays. 5 standard errors."""
    k = 40_000
    st = _state(k, [1.0, 1.0], [0.5, 0.5])
    forget_state(st, np.random.default_rng(2), ("fast",), PerceptionParams())
    assert np.all(np.abs(st.ou_fast.mean(0)) < 5 / np.sqrt(k))
    assert np.all(np.abs(st.ou_fast.var(0) - 1.0) < 5 * np.sqrt(2 / k))
    assert np.all(st.ou_slow == 1.0)


def test_forgetting_the_lock_keeps_its_offset_and_side_and_draws_target_and_ramp():
    """Rule: ``lock`` keeps that a lock is on and its current offset; the target is redrawn on
    the offset's side with |target| in [max(5.5, |offset|), 9] m, the ramp in [0.1, 0.35] m/s;
    a world without a lock is left as it is."""
    k = 5_000
    st = _state(k, [0.0, 0.0], [0.0, 0.0], offset=-6.2, target=-8.0, locked=True)
    forget_state(st, np.random.default_rng(3), ("lock",), PerceptionParams())
    assert np.all(st.locked) and np.all(st.lock_offset_m == -6.2)
    assert np.all((st.lock_target_m <= -6.2) & (st.lock_target_m >= -9.0))
    assert np.all((st.lock_ramp_mps >= 0.1) & (st.lock_ramp_mps <= 0.35))
    assert st.lock_target_m.std() > 0.5 and st.lock_ramp_mps.std() > 0.05
    free = _state(k, [0.0, 0.0], [0.0, 0.0])
    forget_state(free, np.random.default_rng(3), ("lock",), PerceptionParams())
    assert np.all(free.lock_target_m == 0.0) and np.all(free.lock_ramp_mps == 0.2)


def test_a_fork_that_forgets_is_deterministic_in_its_seed_and_differs_only_where_told():
    """Rule: forks forgetting the drift share the present pose and the low-passed error, draw
    their OU afresh from the fork seed (same seed, same draws)."""
    w = TaxiWorld([_scenario(-3.0)], seed=3)
    for _ in range(140):
        w.step()
    a, b = fork(w, 50, seed=7, forget=("drift",)), fork(w, 50, seed=7, forget=("drift",))
    np.testing.assert_array_equal(a.perception.state.ou_slow, b.perception.state.ou_slow)
    np.testing.assert_array_equal(
        a.perception.state.slow_smooth, np.repeat(w.perception.state.slow_smooth, 50, 0)
    )
    assert len(np.unique(a.perception.state.ou_slow[:, 0])) == 50
    assert np.all(a.cte_m == w.cte_m[0])


def test_unknown_parts_to_forget_are_refused(capsys):
    """Rule: a part the oracle cannot forget is an error, not ignored."""
    with pytest.raises(ValueError, match="cannot forget"):
        forget_state(
            _state(2, [0, 0], [0, 0]), np.random.default_rng(0), ("pose",), PerceptionParams()
        )
    for bad in ("drift:1", "level:x", "level:-0.1"):
        with pytest.raises(ValueError):
            forget_parts((bad,))
    assert forget_parts(("drift", "level:0.5")) == {"drift": None, "level": 0.5}
    with pytest.raises(SystemExit):
        main(["--forget", "drift,pose", "--scenarios", "1"])
    assert "cannot forget 'pose'" in capsys.readouterr().err


def test_forgetting_the_level_shifts_level_and_drift_together_by_the_stated_metres():
    """Rule: ``level`` moves the low-passed OU and the OU under it by one shift per copy (the
    drift stays), of LEVEL_SD_M m cte-equivalent: nominal_error's cte moves by sd
    LEVEL_SD_M at degradation 1. 5 standard errors of the variance of k = 40,000 draws."""
    from bench.oracle_bound import LEVEL_SD_M
    from sim.perception import NoiseSource, PerceptionModel

    k, pp = 40_000, PerceptionParams()
    st = _state(k, [0.9, 0.2], [0.5, -0.1])
    forget_state(st, np.random.default_rng(4), ("level",), pp)
    wide = _state(k, [0.9, 0.2], [0.5, -0.1])
    forget_state(wide, np.random.default_rng(4), ("level:0.5",), pp)
    np.testing.assert_allclose(wide.slow_smooth - [0.5, -0.1], 2 * (st.slow_smooth - [0.5, -0.1]))
    np.testing.assert_allclose(st.ou_slow - st.slow_smooth, np.tile([0.4, 0.3], (k, 1)), atol=1e-12)
    m = PerceptionModel(pp, np.zeros(k, int), np.zeros(k, int), NoiseSource(0, np.arange(2)))
    m.state = st
    st.ou_fast[:] = 0.0
    e_cte, _ = m.nominal_error()
    assert abs(e_cte.std() - LEVEL_SD_M) < 5 * LEVEL_SD_M * np.sqrt(0.5 / k)


def test_from_runs_refuses_a_file_that_is_not_saved_runs(tmp_path, capsys):
    """Rule: a wrong file is a usage error naming it, not a traceback."""
    bad = tmp_path / "x.json"
    bad.write_text('{"bench": "closed_loop"}')
    with pytest.raises(SystemExit):
        main(["--from-runs", str(bad)])
    assert "not a --save-runs file" in capsys.readouterr().err


def test_the_free_rule_reads_p_free():
    """Rule: rule ``free`` acts on the fourth column of a tick (p_free), ``wait`` on the third."""
    run = OracleRun(1, 100.0, None, None, 4.0, ((10.0, 3.0, 0.0, 0.3), (11.0, 3.5, 0.4, 0.6)))
    assert first_action_s(run, 0.2) == 11.0 and first_action_s(run, 0.2, "free") == 10.0
    assert action_onsets(run, 0.5) == 0 and action_onsets(run, 0.5, rule="free") == 1
