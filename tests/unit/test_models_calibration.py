"""Split-conformal calibration (models/calibration.py): the coverage guarantee on the
calibration split, the artifact round trip, refusals, and evaluate's before/after report."""

import json
import math

import numpy as np
import pytest
import torch

from models.api import QUANTILES, FeatureSchema, ForecastSpec
from models.artifact import dims_for, load, save
from models.calibration import (
    CalibratedForecaster,
    Calibration,
    conformal_offsets,
    coverage,
    fit,
)
from models.config import PRESETS
from models.errors import ArtifactError, ModelError
from models.evaluate import evaluate
from models.registry import build_module
from models.runtime import TorchForecaster
from models.synthetic import make_dataset
from models.windowing import Normalizer, Part, make_windows

torch.set_num_threads(1)
CAL = make_dataset(16, 200, seed=11)
TEST = make_dataset(8, 150, seed=12)


class TooNarrow:
    """Persistence with a band far too narrow (and biased low): badly under-covers."""

    spec = ForecastSpec("narrow", "cte", 3, 3, 1.0, QUANTILES, FeatureSchema.for_target("cte"))
    z = np.array([-2.6, -2.0, -1.6, 0.0, 1.6, 2.0, 2.6]) * 0.05

    def predict_batch(self, batch):
        last = np.asarray(batch.y_past, np.float64)[:, -1] - 0.2
        return np.broadcast_to(last[:, None, None] + self.z, (len(last), 3, 7)).copy()

    def predict(self, window):
        return self.predict_batch(type("B", (), {"y_past": [window.y_past]}))[0]


def test_conformal_offset_is_the_ceil_n_plus_1_q_th_smallest_score():
    scores = np.arange(1.0, 201.0).reshape(200, 1, 1)  # 1..200
    off = conformal_offsets(scores, (0.9,))
    assert off[0, 0] == 181.0  # ceil(201 * 0.9) = 181
    with pytest.raises(ModelError, match="too few"):
        conformal_offsets(scores[:100], (0.995,))


def test_calibration_split_coverage_is_at_least_q_and_at_most_q_plus_1_plus_q_over_n():
    """Rule (Romano et al. 2019, one-sided per step): on its own split the calibrated
    q-quantile covers ceil((n+1) q) / n of the n windows at each step: at least q and, without
    ties, at most q + (1 + q) / n."""
    cal = fit(TooNarrow(), CAL, Part.TEST)
    n = cal.n_windows
    assert cal.coverage_before[0.995] < 0.9  # the raw band is far too narrow
    for q in QUANTILES:
        assert q - 1e-12 <= cal.coverage_after[q] <= q + (1.0 + q) / n + 1e-12, q


def test_held_out_coverage_is_close_to_the_level():
    """Rule: exchangeable held-out windows are covered at ~q (binomial error, windows overlap:
    a generous 4 sigma of an effective n of a third of the windows)."""
    fc = CalibratedForecaster(TooNarrow(), fit(TooNarrow(), CAL, Part.TEST))
    w = make_windows(TEST, fc.spec.schema, 9, 3, Part.TEST)
    cov = coverage(w.y_future, fc.predict_batch(w.batch()), QUANTILES)
    n_eff = len(w) / 3
    for q in (0.5, 0.95):
        assert abs(cov[q] - q) <= 4 * math.sqrt(q * (1 - q) / n_eff) + 1.0 / len(w), q


def test_calibrated_quantiles_never_cross():
    fc = CalibratedForecaster(TooNarrow(), fit(TooNarrow(), CAL, Part.TEST))
    w = make_windows(TEST, fc.spec.schema, 9, 3, Part.TEST)
    q = fc.predict_batch(w.batch())
    assert (np.diff(q, axis=-1) >= 0).all()


def _tiny(kind="tft"):
    torch.manual_seed(0)
    schema = FeatureSchema.for_target("cte")
    spec = ForecastSpec(kind, "cte", 3, 3, 1.0, QUANTILES, schema)
    params = PRESETS[kind]["tiny"]
    module = build_module(kind, dims_for(spec), params)
    meta = {"data_fingerprint": "0123456789abcdef"}
    return TorchForecaster(module, spec, Normalizer.fit(CAL, schema), params=params, meta=meta)


def test_calibration_lives_in_the_artifact_and_load_applies_it(tmp_path):
    fc = _tiny()
    cal = fit(fc, CAL, None, data_info={"path": "cal.parquet"})
    assert cal.data["part"] == "all" and cal.data["seed"] == CAL.seed
    path = save(fc, tmp_path / "m.npz", extra=cal.to_meta_entry())
    back = load(path)
    assert isinstance(back, CalibratedForecaster)
    assert back.calibration.data["path"] == "cal.parquet"
    batch = make_windows(TEST, fc.spec.schema, 9, 3, Part.TEST).batch(slice(0, 5))
    raw = load(path, calibrated=False).predict_batch(batch)
    want = np.maximum.accumulate(raw + cal.offsets, axis=-1)
    assert np.allclose(back.predict_batch(batch), want, atol=1e-9)
    assert np.allclose(back.predict(batch_window(batch)), want[0], atol=1e-6)
    again = save(back, tmp_path / "again.npz")  # saving a calibrated model keeps it
    assert np.allclose(load(again).calibration.offsets, back.calibration.offsets)


def batch_window(batch):
    from models.api import Window

    return Window(batch.y_past[0], batch.past_real[0], batch.static_cat[0], batch.static_real[0])


def test_calibrating_on_the_training_data_is_refused():
    with pytest.raises(ModelError, match="training data"):
        fit(_tiny(), CAL, Part.TEST, training_fingerprint=_fingerprint(CAL))


def _fingerprint(ds):
    from models.windowing import fingerprint

    return fingerprint(ds)


def test_calibration_that_does_not_fit_the_model_is_an_artifact_error(tmp_path):
    fc = _tiny()
    meta = fit(fc, CAL, Part.TEST).to_meta()
    meta["offsets"] = meta["offsets"][:2]  # h = 2 rows for an h = 3 model
    path = save(fc, tmp_path / "bad.npz", extra={"calibration": meta})
    with pytest.raises(ArtifactError, match="calibration metadata"):
        load(path)
    with pytest.raises(ModelError):
        Calibration.from_meta({"offsets": [[0.0]]}, fc.spec)


def test_evaluate_reports_coverage_before_and_after_and_both_violation_metrics():
    fc = CalibratedForecaster(TooNarrow(), fit(TooNarrow(), CAL, Part.TEST))
    d = json.loads(evaluate(fc, TEST).to_json())
    cov = d["coverage"]
    assert set(cov) == {"raw", "calibrated", "raw_ci95", "calibrated_ci95"}
    assert list(cov["raw"]) == [repr(q) for q in QUANTILES]
    for k in ("raw", "calibrated"):  # each coverage inside its own episode-bootstrap interval
        for q, (lo, hi) in cov[k + "_ci95"].items():
            assert lo <= cov[k][q] <= hi, (k, q)
    assert abs(cov["calibrated"]["0.95"] - 0.95) < abs(cov["raw"]["0.95"] - 0.95)
    assert set(d["violation_raw"]) == set(d["violation"]) == {"0.5", "0.95", "0.975", "0.995"}
    assert d["calibration"]["method"] == "split-conformal-cqr"
    assert "calibrated" not in json.loads(evaluate(TooNarrow(), TEST).to_json())["coverage"]


def test_coverage_interval_resamples_episodes_not_windows():
    """Rule: the interval's unit is the episode. 40 episodes of 50 windows, each episode
    either all covered or all not (its windows are one draw): the interval is as wide as 40
    draws give (about +-15 points at 50 %), not as narrow as 2,000 independent windows would
    (+-2 points); and an episode id per window is all it needs."""
    from models.calibration import coverage_ci95

    rng = np.random.default_rng(1)
    covered = rng.random(40) < 0.5
    episode = np.repeat(np.arange(40), 50)
    y = np.where(np.repeat(covered, 50), -1.0, 1.0)[:, None]  # (N, h = 1)
    q = np.zeros((2000, 1, 1))
    ((lo, hi),) = coverage_ci95(y, q, (0.5,), episode).values()
    share = covered.mean()
    assert lo < share < hi
    assert hi - lo > 0.2  # ~ 2 x 1.96 x sqrt(0.25 / 40) = 0.31
    ((lo1, hi1),) = coverage_ci95(y, q, (0.5,), np.arange(2000)).values()
    assert hi1 - lo1 < 0.06  # as if every window were its own episode: ~0.044


def test_calibrate_command_writes_the_calibrated_artifact_and_refuses_training_data(
    tmp_path, capsys
):
    from cli.main import main
    from models.dataset import save_dataset
    from models.windowing import fingerprint

    cal_path, train_path = tmp_path / "cal.parquet", tmp_path / "train.parquet"
    save_dataset(CAL, cal_path)
    save_dataset(TEST, train_path)
    fc = _tiny()
    fc.meta["data_fingerprint"] = fingerprint(TEST)  # "trained" on TEST
    model = save(fc, tmp_path / "m.npz")
    out = tmp_path / "m_cal.npz"
    args = ["calibrate", "--model", str(model), "--out", str(out)]
    assert main([*args, "--data", str(cal_path)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["calibration"]["path"] == str(cal_path)
    assert summary["coverage_after"]["0.995"] >= 0.995
    assert isinstance(load(out), CalibratedForecaster)
    assert main([*args, "--data", str(train_path)]) == 2
    assert "training data" in capsys.readouterr().err
