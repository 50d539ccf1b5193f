"""Refit on train+validation: train() pools the parts and runs a fixed epoch count; the study's
final stage asks for it with the hp stage's best epoch."""

import math

import pytest
import torch
from test_study_runner import _config, _dataset

from models.api import FeatureSchema
from models.config import TrainConfig
from models.dataset import load_dataset
from models.train import train
from models.windowing import Part, make_windows
from study.errors import StudyConfigError
from study.grid import final_trials, hp_trials, parse_config
from study.hpsearch import candidates_for, refit_epochs, select_best
from study.trial import build_train_config

torch.set_num_threads(1)


def _tiny(**over) -> TrainConfig:
    base = dict(
        horizon=3, context_multiplier=1, preset="tiny", epochs=3, steps_per_epoch=2,
        batch_size=32, progress=False, num_threads=1, max_val_windows=None,
    )  # fmt: skip
    base.update(over)
    return TrainConfig.paper("mqcnn", "cte", **base)


def test_refit_pools_train_and_validation_windows_and_runs_every_epoch(tmp_path):
    ds = load_dataset(_dataset(tmp_path / "ds.parquet"))
    schema = FeatureSchema.for_target("cte")
    n_train = len(make_windows(ds, schema, 3, 3, Part.TRAIN))
    n_val = len(make_windows(ds, schema, 3, 3, Part.VAL))
    # lr so large that the validation loss cannot keep improving: early stopping would cut in.
    plain = train(_tiny(lr=5.0, patience=1, epochs=4), ds)
    refit = train(_tiny(lr=5.0, patience=1, epochs=4, fit_on_train_val=True), ds)
    assert plain.n_train_windows == n_train
    assert refit.n_train_windows == n_train + n_val
    assert len(refit.history) == 4 and refit.best_epoch == 4
    assert refit.forecaster.meta["fit_on_train_val"] is True
    assert len(plain.history) < 4 or plain.best_epoch == 4  # sanity of the premise


def test_refit_keeps_the_last_weights_not_the_best_validation_ones(tmp_path):
    ds = load_dataset(_dataset(tmp_path / "ds.parquet"))
    a = train(_tiny(epochs=2, fit_on_train_val=True, seed=3), ds)
    b = train(_tiny(epochs=3, fit_on_train_val=True, seed=3), ds)
    wa = a.forecaster.module.state_dict()
    wb = b.forecaster.module.state_dict()
    assert any(not torch.equal(wa[k], wb[k]) for k in wa)  # epoch 3 changed the weights
    assert b.best_epoch == 3


def _refit_study(tmp_path, **over):
    ds = _dataset(tmp_path / "ds.parquet")
    return _config(ds, refit=True, training={"epochs": 9}, **over)


def test_final_stage_refits_for_the_chosen_candidates_median_best_epoch(tmp_path):
    c = _refit_study(tmp_path)
    cands = candidates_for(c)
    rows = []
    for t in hp_trials(c, cands):
        # candidate 1 (lr 1e-3) has the lowest loss; its runs stopped best at epochs 2 and 5.
        loss = 0.1 if t.candidate == 1 else 1.0
        best_epoch = (2, 5)[t.run] if t.candidate == 1 else 7
        rows.append({"model": t.model, "target": t.target, "horizon": t.horizon,
                     "context_multiplier": t.context_multiplier, "candidate": t.candidate,
                     "val_loss": loss, "best_epoch": best_epoch})  # fmt: skip
    best = select_best(c, cands, rows)
    epochs = refit_epochs(best, cands, rows)
    assert set(epochs.values()) == {5}  # upper median of (2, 5)
    for t in final_trials(c, best, epochs):
        cfg = build_train_config(t, "cpu")
        assert cfg.fit_on_train_val is True and cfg.epochs == 5
    for t in hp_trials(c, cands):
        cfg = build_train_config(t, "cpu")
        assert cfg.fit_on_train_val is False and cfg.epochs == 9


def test_without_refit_final_trials_train_like_the_hp_runs(tmp_path):
    c = _config(_dataset(tmp_path / "ds.parquet"), training={"epochs": 9})
    cands = candidates_for(c)
    for t in final_trials(c, select_best(c, cands, []), {("tft", "cte", 3, 3): 2}):
        cfg = build_train_config(t, "cpu")
        assert cfg.fit_on_train_val is False and cfg.epochs == 9


def test_refit_epochs_ignore_runs_without_a_best_epoch():
    best = {("mqcnn", "cte", 3, 3): (("lr", 0.001),)}
    cands = {"mqcnn": [(("lr", 0.001),)]}
    row = {"model": "mqcnn", "target": "cte", "horizon": 3, "context_multiplier": 3,
           "candidate": 0, "best_epoch": math.nan}  # fmt: skip
    assert refit_epochs(best, cands, [row]) == {}


@pytest.mark.parametrize(
    ("over", "words"),
    [({"refit": "yes"}, ["refit", "yes"]), ({"eval_max_episodes": 0}, ["eval_max_episodes", "0"])],
)
def test_bad_refit_or_eval_subset_is_an_error_naming_key_and_value(tmp_path, over, words):
    with pytest.raises(StudyConfigError) as e:
        _config(_dataset(tmp_path / "ds.parquet"), **over)
    assert all(w in str(e.value) for w in words)


def test_parse_config_accepts_refit_and_eval_subset(tmp_path):
    c = _config(_dataset(tmp_path / "ds.parquet"), refit=True, eval_max_episodes=4)
    assert c.refit is True and c.eval_max_episodes == 4
    assert parse_config({**c.source}).refit is True


def test_lr_decay_halves_the_rate_after_each_run_of_epochs_without_improvement(
    tmp_path, monkeypatch
):
    """Rule (models.config.TrainConfig.lr_decay_patience): after every lr_decay_patience
    epochs in a row without a better validation loss the learning rate halves; 0 keeps it."""
    import models.train as mt

    ds = load_dataset(_dataset(tmp_path / "ds.parquet"))
    losses = [1.0, 0.5, 0.6, 0.7, 0.4, 0.8, 0.9]  # scripted validation losses, epochs 1-7

    scripted = iter(losses)
    monkeypatch.setattr(mt, "_mean_loss", lambda *_: next(scripted))
    decayed = train(_tiny(lr=1e-3, patience=9, epochs=7, lr_decay_patience=2), ds)
    # epochs 3-4 without improvement -> halved from epoch 5; 6-7 -> halved after 7 (unseen)
    assert [e.lr for e in decayed.history] == [1e-3] * 4 + [5e-4] * 3
    assert decayed.best_epoch == 5
    scripted = iter(losses)  # the patched lambda reads this name: a fresh script
    constant = train(_tiny(lr=1e-3, patience=9, epochs=7), ds)
    assert {e.lr for e in constant.history} == {1e-3}


def test_lr_decay_patience_below_zero_is_a_config_error():
    with pytest.raises(Exception, match="lr_decay_patience"):
        _tiny(lr_decay_patience=-1)
