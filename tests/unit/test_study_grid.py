"""Study config validation, trial lists, seeds, hyper-parameter candidates and selection."""

from pathlib import Path

import pytest

from study.errors import StudyConfigError
from study.grid import derive_seed, final_trials, hp_trials, load_config, parse_config
from study.hpsearch import candidates_for, grid_candidates, random_candidates, select_best
from study.trial import build_train_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def _raw(**over):
    raw = {
        "dataset": {"generate": {"scenarios": 4, "seed": 0}},
        "models": ["tft", "deepar"],
        "targets": ["cte"],
        "horizons": [3, 12],
        "context_multipliers": [1, 3],
        "reference": {"h": 3, "cm": 3},
        "repetitions": 2,
        "hpsearch": {
            "strategy": "grid",
            "runs_per_candidate": 2,
            "space": {"common": {"lr": [1e-3, 1e-2]}, "tft": {"heads": [1, 4]}},
        },
    }
    raw.update(over)
    return raw


def test_paper_config_is_the_full_protocol():
    c = load_config(CONFIGS / "study_paper.yaml")
    cands = candidates_for(c)
    # 27 common combinations x model-specific ranges of the paper's hyper-parameter table
    assert {m: len(v) for m, v in cands.items()} == {
        "tft": 27 * 18, "mqcnn": 27 * 12, "seq2seq": 27 * 6, "deepar": 27 * 12
    }  # fmt: skip
    assert len(hp_trials(c, cands)) == sum(len(v) for v in cands.values()) * 2 * 5
    final = final_trials(c, select_best(c, cands, []))
    assert len(final) == 4 * 2 * 6 * 30
    assert c.windows == ((3, 1), (3, 3), (3, 9), (12, 1), (12, 3), (12, 9))


@pytest.mark.parametrize("name", ["study_smoke.yaml", "study_mid.yaml", "study_mid_session.yaml"])
def test_shipped_configs_build_valid_train_configs(name):
    c = load_config(CONFIGS / name)
    cands = candidates_for(c)
    for t in hp_trials(c, cands)[:8] + final_trials(c, select_best(c, cands, []))[:8]:
        cfg = build_train_config(t, "cpu")
        assert (cfg.kind, cfg.target, cfg.horizon, cfg.seed) == (
            t.model,
            t.target,
            t.horizon,
            t.seed,
        )


def test_mid_config_is_the_issues_mid_size_study():
    c = load_config(CONFIGS / "study_mid.yaml")
    assert c.repetitions >= 5 and c.horizons == (3,) and c.context_multipliers == (1, 3, 9)
    assert set(c.targets) == {"cte", "he"} and len(c.models) == 4


@pytest.mark.parametrize(
    ("over", "words"),
    [
        ({"models": ["tft", "lstm"]}, ["models", "'lstm'"]),
        ({"horizons": [3, 0]}, ["horizons", "0"]),
        ({"reference": {"h": 6, "cm": 3}}, ["reference", "h"]),
        ({"repetitions": 0}, ["repetitions", "0"]),
        ({"colour": "red"}, ["unknown key", "colour"]),
        ({"hpsearch": {"strategy": "bayes"}}, ["hpsearch.strategy", "'bayes'"]),
        ({"hpsearch": {"strategy": "random"}}, ["hpsearch.candidates"]),
        ({"dataset": {"path": "a", "generate": {}}}, ["dataset", "exactly one"]),
    ],
)
def test_bad_config_value_is_an_error_naming_key_and_value(over, words):
    with pytest.raises(StudyConfigError) as exc:
        parse_config(_raw(**over))
    for w in words:
        assert w in str(exc.value)


def test_unknown_hyper_parameter_is_rejected_with_the_known_names():
    c = parse_config(_raw(hpsearch={"strategy": "grid", "space": {"tft": {"heds": [1]}}}))
    t = hp_trials(c, candidates_for(c))[0]
    with pytest.raises(StudyConfigError, match="heds"):
        build_train_config(t, "cpu")


def test_trial_ids_and_seeds_are_unique_and_stable():
    c = parse_config(_raw())
    cands = candidates_for(c)
    trials = hp_trials(c, cands) + final_trials(c, select_best(c, cands, []))
    assert len({t.trial_id for t in trials}) == len(trials)
    assert len({t.seed for t in trials}) == len(trials)
    again = hp_trials(parse_config(_raw()), cands)
    assert [t.seed for t in again] == [t.seed for t in trials[: len(again)]]
    assert derive_seed(1, "x") != derive_seed(2, "x")


def test_fingerprint_changes_when_anything_that_shapes_the_result_changes():
    c = parse_config(_raw())
    t = hp_trials(c, candidates_for(c))[0]
    c2 = parse_config(_raw(training={"epochs": 2}))
    t2 = hp_trials(c2, candidates_for(c2))[0]
    assert t.trial_id == t2.trial_id and t.fingerprint() != t2.fingerprint()


def test_grid_is_the_cartesian_product_and_random_a_seeded_subset():
    space = (("a", (1, 2, 3)), ("b", ("x", "y")))
    full = grid_candidates(space)
    assert len(full) == 6 and full[0] == (("a", 1), ("b", "x"))
    r1, r2 = random_candidates(space, 3, seed=5), random_candidates(space, 3, seed=5)
    assert r1 == r2 and len(set(r1)) == 3 and set(r1) <= set(full)
    assert random_candidates(space, 10, seed=5) == full


def test_best_candidate_has_lowest_mean_validation_loss_ties_to_lower_index():
    c = parse_config(_raw(models=["tft"]))
    cands = candidates_for(c)  # 2 lr x 2 heads = 4 candidates
    rows = []
    losses = {0: [0.5, 0.5], 1: [0.2, 0.6], 2: [0.3, 0.3], 3: [0.1, 0.9]}
    for ci, vals in losses.items():
        for v in vals:
            rows.append({"model": "tft", "target": "cte", "horizon": 3, "context_multiplier": 3,
                         "candidate": ci, "val_loss": v})  # fmt: skip
    best = select_best(c, cands, rows)
    assert best[("tft", "cte", 3, 3)] == cands["tft"][2]  # mean 0.3 beats 0.4, 0.5, 0.5
    rows = [dict(r, val_loss=1.0) for r in rows]
    assert select_best(c, cands, rows)[("tft", "cte", 3, 3)] == cands["tft"][0]


def test_final_trials_reuse_the_reference_choice_for_every_window():
    c = parse_config(_raw(models=["tft"]))
    cands = candidates_for(c)
    best = {("tft", "cte", 3, 3): cands["tft"][3]}
    final = final_trials(c, best)
    assert len(final) == 4 * 2 and all(t.hparams == cands["tft"][3] for t in final)


def test_hyper_parameters_reach_the_train_config():
    c = parse_config(_raw(models=["deepar"], training={"preset": "tiny", "epochs": 2},
                          hpsearch={"strategy": "grid", "space": {"deepar": {
                              "cell": ["LSTM"], "hidden_size": [40], "lr": [1e-2], "batch_size": [64]}}}))  # fmt: skip
    t = hp_trials(c, candidates_for(c))[0]
    cfg = build_train_config(t, "cpu")
    assert (cfg.lr, cfg.batch_size, cfg.epochs, cfg.preset) == (1e-2, 64, 2, "tiny")
    assert (cfg.model_params.cell, cfg.model_params.hidden_size) == ("lstm", 40)


@pytest.mark.parametrize("key", ["epochz", "seed"])
def test_unknown_or_reserved_training_key_is_a_config_error(key):
    c = parse_config(_raw(training={key: 1}))
    t = hp_trials(c, candidates_for(c))[0]
    with pytest.raises(StudyConfigError, match=f"training: unknown or reserved key.*{key}"):
        build_train_config(t, "cpu")
