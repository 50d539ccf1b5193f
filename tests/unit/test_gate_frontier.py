"""bench/gate_frontier.py: the counterfactual loop is exact, and the gates see what the model was
trained on."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench import gate_frontier as gf
from bench.closed_loop import scenarios_for

SEED = 20001


@pytest.fixture(scope="module")
def draw():
    scen = scenarios_for(12, SEED, 4.0)
    free = gf.run_all(scen, SEED, record=True, parts=True, workers=1)
    return scen, free


def _firsts(runs) -> np.ndarray:
    """(first cte violation s, first he violation s) per run, NaN: none."""
    return np.array([(fc, fh) for _, fc, fh in runs])


def test_a_vehicle_world_depends_on_its_own_handover_only(draw):
    """Rule: each vehicle draws its randomness from (seed, index) alone, so re-simulating
    without an action reproduces the free run, and one vehicle's handover leaves the others'
    runs as they were: the re-simulation differs from the free run by the action only."""
    scen, free = draw
    again = gf.run_all(scen, SEED, workers=1)
    np.testing.assert_array_equal(_firsts(again), _firsts(free))
    violating = next(i for i, (_, fc, _) in enumerate(free) if not math.isnan(fc) and fc > 12)
    pilot = np.full(len(scen), np.inf)
    pilot[violating] = 11.0
    acted = gf.run_all(scen, SEED, pilot, workers=1)
    others = [i for i in range(len(scen)) if i != violating]
    np.testing.assert_array_equal(_firsts(acted)[others], _firsts(free)[others])
    assert math.isnan(_firsts(acted)[violating, 0])  # the pilot at 11 s on the truth prevents it


def test_windows_are_the_training_windows():
    """Rule: the forecaster is asked on the windows it was trained on: at whole seconds the
    bench's windows equal models.windowing's windows of the dataset generated for the same
    seed (same scenarios, same noise), input by input."""
    from models.artifact import load_default
    from models.windowing import Part, make_windows
    from sim.generate import generate_dataset
    from sim.scenarios import sample_scenarios

    n, seed = 3, 77
    spec = load_default("cte").spec
    k, h = spec.horizon * spec.context_multiplier, spec.horizon
    ds = generate_dataset(n, seed, workers=1, progress=False)
    ref = make_windows(ds, spec.schema, k, h, Part.TRAIN)
    scen = sample_scenarios(n, seed)
    runs = gf.run_all(scen, seed, record=True, workers=1)
    for e in range(n):
        sel = np.flatnonzero(ref.episode == e)[::7]
        ticks = ref.origin[sel] * gf.MAX_CADENCE_HZ
        b = gf.windows_at(runs[e][0], scen[e], spec, ticks, gf.MAX_CADENCE_HZ)
        np.testing.assert_allclose(b.y_past, ref.y_past[sel], atol=1e-4)
        np.testing.assert_allclose(b.past_real, ref.past_real[sel], atol=1e-4)
        np.testing.assert_array_equal(b.static_cat, ref.static_cat[sel])
        np.testing.assert_allclose(b.static_real, ref.static_real[sel], atol=1e-5)


def test_a_window_reaching_before_the_run_is_refused(draw):
    """Rule: no window is padded with made-up history."""
    from models.artifact import load_default

    scen, free = draw
    spec = load_default("cte").spec
    with pytest.raises(ValueError, match="before the run"):
        gf.windows_at(free[0][0], scen[0], spec, np.array([4]), gf.MAX_CADENCE_HZ)


def test_a_silent_gate_prevents_nothing_and_stops_no_nominal_run(draw):
    """Rule (the closed-loop bench's definitions): prevented counts re-simulated runs without a
    cte violation; without a firing the re-simulation is the free run."""
    _, free = draw
    s = gf.score(free, free, {}, 10.0, 1.0)
    assert s["prevented"] == 0 and s["false_interventions"] == 0
    assert s["violations_preventable"] == sum(
        1 for _, fc, _ in free if not math.isnan(fc) and fc >= 10.0
    )


def test_a_firing_in_every_run_counts_every_nominal_run_once(draw):
    """Rule: a false intervention is a firing in a run with no cte or he violation; a run
    fires at most once; the pilot who takes over early on the true state prevents."""
    scen, free = draw
    fire = {i: 10.0 for i in range(len(scen))}
    pilot = np.full(len(scen), 10.0 + gf.PILOT_REACTION_S)
    acted = gf.run_all(scen, SEED, pilot, workers=1)
    s = gf.score(free, acted, fire, 10.0, 2.0)
    nominal = sum(1 for _, fc, fh in free if math.isnan(fc) and math.isnan(fh))
    assert s["false_interventions"] == nominal == len(s["fi_max_abs_cte_m"])
    assert s["false_interventions_per_hour"] == round(nominal / 2.0, 2)
    assert s["violations_preventable"] > 0
    assert s["prevented"] == s["violations_preventable"]


def test_classifier_features_are_mirror_symmetric(draw):
    """Rule: the features are seen from the nearer edge: mirroring every signed quantity (a
    run on the other side of the centerline) leaves them unchanged."""
    _, free = draw
    samples = free[0][0]
    mirrored = samples.copy()
    signed = [0, 1, 2, 3, 5, 6, 7, 8]  # all but the speed
    mirrored[:, signed] *= -1.0
    j = 15 * gf.MAX_CADENCE_HZ
    for knows in gf.KNOWS:
        a = gf.features(samples, j, knows, gf.error_history(samples))
        b = gf.features(mirrored, j, knows, gf.error_history(mirrored))
        assert a == pytest.approx(b), knows
    assert len(gf.features(samples, j)) == len(a) - 4


def test_error_history_is_causal_and_follows_a_step():
    """Rule: the averaged error at a tick uses no later sample, and a persistent error step
    is followed with the exponential average's time constant (1 - exp(-n / tau) after n s)."""
    per_s = gf.MAX_CADENCE_HZ
    samples = np.zeros((60 * per_s, 5))
    samples[20 * per_s :, 2] = 1.0  # the estimator's cte 1 m off from 20 s on
    h = gf.error_history(samples)
    assert np.all(h[: 20 * per_s] == 0.0)
    for c, tau in enumerate(gf.HISTORY_TAUS_S):
        n = 10  # seconds after the step (the step's own sample counts as the first)
        assert h[(20 + n - 1) * per_s, 2 * c] == pytest.approx(1.0 - math.exp(-n / tau))
    cut = samples.copy()
    cut[40 * per_s :] = 9.0
    np.testing.assert_array_equal(gf.error_history(cut)[: 40 * per_s], h[: 40 * per_s])


def test_decision_ticks_stop_before_the_first_violation():
    """Rule: a gate decides only while the run is still within the limits."""
    samples = np.zeros((400, 5))
    ticks = gf.decision_ticks(samples, 50.0, 10.0)
    assert ticks[0] == 10 * gf.MAX_CADENCE_HZ and ticks[-1] == 50 * gf.MAX_CADENCE_HZ - 1
    assert gf.decision_ticks(samples, math.nan, 10.0)[-1] == 398


def test_adaptation_that_only_measures_leaves_the_gate_unchanged(draw):
    """Rule (companion/adaptation.py): with step 0 the tracker measures coverage and moves no
    offset, so the gate's breach times are the unadapted ones at every 1 Hz tick."""
    from models.artifact import load_default

    scen, free = draw
    fc = load_default("cte")
    plain = gf.forecaster_breach(free, scen, fc, [0.95], 10.0)
    measured = gf.forecaster_breach(free, scen, fc, [0.95], 10.0, (0.975, 0.0, 1.5))
    compared = 0
    for (t0, b0), (t1, b1) in zip(plain, measured, strict=True):
        common, i0, i1 = np.intersect1d(t0, t1, return_indices=True)
        # equal up to float32 inference in batches of another size
        np.testing.assert_allclose(b1[0.95][i1], b0[0.95][i0], rtol=1e-5)
        compared += int(np.isfinite(b0[0.95][i0]).sum())
    assert compared > 0


def test_the_bench_runs_end_to_end_and_prints_its_json(capsys):
    """Rule (benchmarks print JSON): the CLI scores each requested gate once, with the
    closed-loop bench's fields, on a small draw."""
    import json

    rc = gf.main(
        ["--scenarios", "30", "--seed", "20001", "--gates", "forecaster", "--margins", "1,0"]
        + ["--cadences", "1", "--quantiles", "0.95", "--adapt", "0.1:1.5", "--workers", "1"]
        + ["--quiet"]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["bench"] == "gate_frontier" and out["nominal_hours"] > 0
    assert [(r["margin_s"], r["adapt"] is None) for r in out["rows"]] == [
        (1.0, True),
        (0.0, True),
        (1.0, False),
        (0.0, False),
    ]
    for r in out["rows"]:
        assert 0 <= r["prevented"] <= r["violations_preventable"]
        assert r["false_interventions"] == len(r["fi_max_abs_cte_m"])
    # a smaller margin fires at a subset of the ticks: never more false interventions
    one, zero = out["rows"][0], out["rows"][1]
    assert zero["false_interventions"] <= one["false_interventions"]


def test_the_bench_refuses_a_level_the_model_does_not_have(capsys):
    """Rule: bad arguments are refused with a message, not silently replaced."""
    with pytest.raises(SystemExit):
        gf.main(["--scenarios", "2", "--quantiles", "0.9", "--gates", "forecaster", "--quiet"])
    assert "model's levels" in capsys.readouterr().err
    for bad in ("0.99:2:0.1", "0.975:2"):
        with pytest.raises(SystemExit):
            gf.main(["--scenarios", "2", "--warnings", bad, "--gates", "forecaster", "--quiet"])
        assert "--warnings" in capsys.readouterr().err


def test_warning_replay_with_a_measuring_tracker_is_the_unadapted_policy(draw):
    """Rule (companion/adaptation.py): adaptation with step 0 moves no offset, so the policy's
    warnings are those without adaptation; every warning lies inside its run and begins no
    earlier than the first forecastable cycle."""
    import dataclasses

    from companion.config import default_config
    from companion.decisions import Requirement
    from models.artifact import load_default

    scen, free = draw
    base = default_config().policy_for(Requirement.CTE)
    cfg = dataclasses.replace(base, debounce_cycles=2)
    plain, measured = gf.warning_timelines(
        free, scen, load_default("cte"), [(cfg, None), (cfg, (cfg.quantile, 0.0, 1.5))], 4.75, 10.0
    )
    assert [tl.warnings for tl in plain] == [tl.warnings for tl in measured]
    assert sum(len(tl.warnings["cte"]) for tl in plain) > 0
    for tl in plain:
        for start, end in tl.warnings["cte"]:
            assert 10.0 <= start < end <= tl.duration_s
