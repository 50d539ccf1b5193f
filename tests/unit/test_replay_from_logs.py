"""`companion dataset from-logs`: flight logs -> a dataset the simulator's loader accepts."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from rounding import U32

from companion.config import default_config
from models.dataset import COLUMNS, load_dataset, save_dataset
from replay.errors import ReplayError
from replay.from_logs import dataset_from_logs
from replay.synth import NOMINAL, VIOLATING, synth_packets, write_tlog


def _metric_of(y: np.ndarray, x: np.ndarray) -> bool:
    """y = |x| - 5, both stored float32 from float64: x and y each rounded once (u32 |x|,
    u32 |y|), and the check's own float32 subtraction once more (u32 |y|)."""
    err = np.abs(y.astype(np.float64) - (np.abs(x.astype(np.float64)) - 5.0))
    return bool(np.all(err <= U32 * (np.abs(x) + 2 * np.abs(y))))


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("fromlogs")
    out = []
    for name, (scenario, seed, index) in (("v", VIOLATING), ("n", NOMINAL)):
        p = d / f"{name}.tlog"
        write_tlog(p, synth_packets(scenario, seed, index, max_s=40.0, preroll_s=5.0))
        out.append(p)
    return out


def test_dataset_has_the_simulator_schema_and_loads(tmp_path, logs):
    ds = dataset_from_logs([str(p) for p in logs], default_config())
    path = tmp_path / "ds.parquet"
    save_dataset(ds, path)
    back = load_dataset(path)
    assert back.dt_s == 1.0 and back.n_episodes == 2
    for name, dtype in COLUMNS:
        assert back.columns[name].dtype == np.dtype(dtype)
    assert back.generator["episodes_per_log"] == {str(logs[0]): 1, str(logs[1]): 1}


def test_one_episode_per_taxi_run_resampled_to_one_second(logs):
    ds = dataset_from_logs([str(logs[0])], default_config())
    assert ds.n_episodes == 1
    t = ds.episode(0)["t_s"]
    assert t[0] == 0.0 and np.allclose(np.diff(t), 1.0)
    # The 5 s stationary pre-roll is not part of the run; the run lasts ~40 s.
    assert 37 <= len(t) <= 41


def test_static_covariates_come_from_the_episode_tracker(logs):
    ds = dataset_from_logs([str(logs[0])], default_config())
    st = ds.static()
    scenario = VIOLATING[0]
    assert int(st["period"][0]) == 1  # afternoon at KMWH on the synthetic UTC time
    assert int(st["cloud"][0]) == 0  # from the config
    assert st["start_cte_m"][0] == pytest.approx(scenario.start_cte_m, abs=0.3)
    assert st["start_he_deg"][0] == pytest.approx(math.degrees(scenario.start_he_rad), abs=1.0)


def test_metrics_follow_the_fused_state_and_thresholds(logs):
    ds = dataset_from_logs([str(logs[0])], default_config())
    c = ds.columns
    for y, x in (("y_cte_m", "cte_act_m"), ("y_he_deg", "he_act_deg")):
        assert _metric_of(c[y], c[x]), y
    assert np.all(np.abs(c["cte_act_m"]) < 15) and np.all(c["speed_mps"] > 1.0)


def test_log_without_estimator_outputs_is_one_clear_error(tmp_path):
    scenario, seed, index = NOMINAL
    recs = [
        r
        for r in synth_packets(scenario, seed, index, max_s=10.0)
        if r[1][7] != 251  # drop NAMED_VALUE_FLOAT (msg id 251, MAVLink 2 byte 7)
    ]
    p = tmp_path / "noest.tlog"
    write_tlog(p, recs)
    with pytest.raises(ReplayError, match="no taxi run with estimator outputs"):
        dataset_from_logs([str(p)], default_config())


@pytest.mark.slow
def test_from_logs_dataset_trains(tmp_path, logs):
    ds = dataset_from_logs([str(p) for p in logs], default_config())
    data = tmp_path / "ds.parquet"
    save_dataset(ds, data)
    out = tmp_path / "m.pt"
    cmd = [sys.executable, "-m", "cli", "train", "--model", "seq2seq", "--target",
           "cte", "--data", str(data), "--out", str(out), "--epochs", "1", "--preset", "tiny",
           "--threads", "1", "--quiet"]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    import models

    f = models.load(str(out))
    assert f.spec.target == "cte" and f.spec.dt_s == 1.0
