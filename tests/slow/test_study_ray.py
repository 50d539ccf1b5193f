"""The Ray backend gives the same rows as the local backends for the same seeds."""

import csv
from pathlib import Path

import pytest

from study.grid import parse_config
from study.runner import run_study
from study.schema import MEASURED_COLUMNS

pytestmark = pytest.mark.slow


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as fh:
        rows = [
            {k: v for k, v in r.items() if k not in MEASURED_COLUMNS} for r in csv.DictReader(fh)
        ]
    return sorted(rows, key=lambda r: r["trial_id"])


def _config(ds_path: Path, **over):
    raw = {
        "name": "ray-eq",
        "dataset": {"path": str(ds_path)},
        "models": ["seq2seq", "mqcnn"],
        "targets": ["cte"],
        "horizons": [3],
        "context_multipliers": [1, 3],
        "reference": {"h": 3, "cm": 3},
        "repetitions": 2,
        "seed": 5,
        "training": {
            "preset": "tiny",
            "epochs": 1,
            "patience": 1,
            "max_train_windows": 300,
            "max_val_windows": 200,
        },  # fmt: skip
        "hpsearch": {
            "strategy": "grid",
            "runs_per_candidate": 1,
            "space": {"common": {"lr": [1e-3, 1e-2]}},
        },  # fmt: skip
        "latency_windows": 5,
    }
    raw.update(over)
    return parse_config(raw)


@pytest.fixture(scope="module")
def ray_module():
    return pytest.importorskip("ray", reason="ray is not installed (pip install '.[cluster]')")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from models.dataset import save_dataset
    from sim.generate import generate_dataset

    path = tmp_path_factory.mktemp("ray") / "ds.parquet"
    save_dataset(generate_dataset(8, 4, workers=1, progress=False), path)
    return path


def test_ray_backend_rows_equal_local_rows_with_the_stand_in_trial(ray_module, dataset, tmp_path):
    from study.testing import synthetic_trial

    cfg = _config(dataset)
    run_study(
        cfg, tmp_path / "serial", trial_fn=synthetic_trial, progress=False, write_tables=False
    )
    run_study(cfg, tmp_path / "ray", backend="ray", workers=2, trial_fn=synthetic_trial,
              progress=False, write_tables=False)  # fmt: skip
    for name in ("results.csv", "hp_results.csv", "per_scenario.csv"):
        assert _rows(tmp_path / "ray" / name) == _rows(tmp_path / "serial" / name), name


def test_ray_and_process_pool_train_the_same_models_as_in_process(ray_module, dataset, tmp_path):
    pytest.importorskip("models.train", reason="models.train (the forecasters) not available")
    cfg = _config(dataset)
    run_study(cfg, tmp_path / "serial", progress=False, write_tables=False)
    run_study(cfg, tmp_path / "ray", backend="ray", workers=2, progress=False, write_tables=False)
    run_study(
        cfg, tmp_path / "pool", backend="local", workers=2, progress=False, write_tables=False
    )
    serial = _rows(tmp_path / "serial" / "results.csv")
    assert len(serial) == 2 * 2 * 2
    assert _rows(tmp_path / "ray" / "results.csv") == serial
    assert _rows(tmp_path / "pool" / "results.csv") == serial
    assert _rows(tmp_path / "ray" / "per_scenario.csv") == _rows(
        tmp_path / "serial" / "per_scenario.csv"
    )
