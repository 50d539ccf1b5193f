"""Small training runs: models learn an obviously predictable series, early stopping, CLI."""

import json

import numpy as np
import pytest
import torch

from models.api import FeatureSchema
from models.config import TrainConfig
from models.synthetic import make_dataset
from models.train import train
from models.windowing import Part, make_windows

pytestmark = pytest.mark.slow
torch.set_num_threads(1)


def _ramp_dataset(n_episodes: int = 12, n_steps: int = 60):
    """Every episode's metric is a straight line with its own slope: y = a + b t."""
    ds = make_dataset(n_episodes, n_steps, seed=5)
    cols = dict(ds.columns)
    rng = np.random.default_rng(0)
    ramps = []
    for _ in range(n_episodes):
        a, b = rng.uniform(-8, -2), rng.uniform(-0.1, 0.1)
        ramps.append(a + b * np.arange(n_steps))
    cols["y_cte_m"] = np.concatenate(ramps).astype(np.float32)
    return type(ds)(cols, ds.dt_s, ds.seed, ds.runway, ds.generator)


@pytest.mark.parametrize("kind", ["tft", "mqcnn", "seq2seq"])
def test_model_learns_a_ramp_to_small_error(kind):
    ds = _ramp_dataset()
    cfg = TrainConfig(
        kind=kind,
        target="cte",
        preset="tiny",
        epochs=30,
        batch_size=32,
        lr=3e-3,
        patience=30,
        progress=False,
        seed=0,
    )
    result = train(cfg, ds)
    test = make_windows(ds, FeatureSchema.for_target("cte"), 9, 3, Part.TEST)
    pred = result.forecaster.predict_batch(test.batch())
    median_err = np.abs(pred[:, :, 3] - test.y_future).mean()
    spread = np.abs(test.y_future - test.y_future.mean()).mean()
    assert median_err < 0.15 * spread, (median_err, spread)
    assert result.history[-1].val_loss < result.history[0].val_loss


def test_deepar_likelihood_training_reduces_validation_nll():
    ds = _ramp_dataset()
    cfg = TrainConfig(
        kind="deepar",
        target="cte",
        preset="tiny",
        epochs=6,
        batch_size=32,
        lr=1e-2,
        patience=6,
        progress=False,
    )
    result = train(cfg, ds)
    assert result.history[-1].val_loss < result.history[0].val_loss


def test_early_stopping_keeps_the_best_epoch():
    ds = make_dataset(6, 40, seed=1)
    cfg = TrainConfig(
        kind="seq2seq",
        target="he",
        preset="tiny",
        epochs=40,
        batch_size=16,
        lr=5e-2,
        patience=2,
        progress=False,
    )
    result = train(cfg, ds)
    losses = [e.val_loss for e in result.history]
    assert result.best_epoch == int(np.argmin(losses)) + 1
    assert len(losses) < 40 or result.best_epoch >= 38


def test_cli_train_then_evaluate_prints_the_specified_json(tmp_path, capsys):
    from cli.main import main
    from models.dataset import save_dataset

    data = tmp_path / "d.parquet"
    save_dataset(make_dataset(10, 60, seed=2), data)
    out = tmp_path / "m.pt"
    rc = main(
        [
            "train",
            "--model",
            "mqcnn",
            "--target",
            "cte",
            "--data",
            str(data),
            "--horizon",
            "3",
            "--context-multiplier",
            "3",
            "--out",
            str(out),
            "--epochs",
            "2",
            "--preset",
            "tiny",
            "--quiet",
            "--seed",
            "1",
        ]
    )
    assert rc == 0 and out.is_file()
    capsys.readouterr()
    assert main(["evaluate", "--model", str(out), "--data", str(data), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report["q_risk"]) == {"0.005", "0.025", "0.05", "0.5", "0.95", "0.975", "0.995"}
    assert set(report["violation"]) == {"0.5", "0.95", "0.975", "0.995"}
    for v in (*report["violation"].values(), *report["baselines"].values()):
        assert {"tp", "fp", "fn", "precision", "recall", "f3"} <= set(v)
    assert set(report["baselines"]) == {"reactive", "persistence"}
    assert "margin" in report["baselines"]["reactive"]
    assert "lead_time_s" in report
    assert main(["evaluate", "--model", str(tmp_path / "missing.pt"), "--data", str(data)]) == 2
