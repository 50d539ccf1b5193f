"""A stand-in trial function for testing the study machinery without training anything.

``synthetic_trial`` has the signature of ``trial.execute_trial``: it loads the shared dataset
(so data shipping is exercised on every backend), and returns a full metrics row and real
per-scenario counts whose values are a pure function of the trial's seed and the dataset.
``slow_synthetic_trial`` also sleeps, so a test can kill a study part-way.
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np

from study.grid import Trial
from study.schema import IDENTITY_COLUMNS, qkey, violation_quantiles
from study.trial import TrialOptions, TrialResult, load_shared_dataset

# Smaller is better: the stand-in ranks the models like the paper's ACT results.
_QUALITY = {"tft": 0.2, "deepar": 0.5, "mqcnn": 0.7, "seq2seq": 1.0}


def synthetic_trial(trial: Trial, dataset_arg: Any, options: TrialOptions) -> TrialResult:
    from models.api import FeatureSchema
    from models.windowing import Part, make_windows

    ds = load_shared_dataset(dataset_arg, options.dataset_fingerprint)
    rng = np.random.default_rng(trial.seed)
    quality = _QUALITY[trial.model] * (1.0 + 0.1 * trial.horizon / 3.0)
    lr = float(dict(trial.hparams).get("lr", 1e-3))
    row: dict[str, Any] = {k: getattr(trial, k) for k in IDENTITY_COLUMNS if k != "trial_id"}
    row["trial_id"] = trial.trial_id
    row["hparams"] = json.dumps(dict(trial.hparams), sort_keys=True)
    row["val_loss"] = quality * (1.0 + abs(np.log10(lr) + 3.0)) + 0.01 * rng.random()
    for q in options.quantiles:
        row[f"qrisk_{qkey(q)}"] = 0.05 * quality * (1.0 + abs(q - 0.5)) + 0.002 * rng.random()
    schema = FeatureSchema.for_target(trial.target)
    part = Part.TEST if trial.stage == "final" else Part.VAL
    k = trial.horizon * trial.context_multiplier
    w = make_windows(ds, schema, k, trial.horizon, part)
    actual = w.y_future.max(axis=1) >= 0.0
    scenarios = []
    totals = {qkey(q): [0, 0, 0] for q in violation_quantiles(options.quantiles)}
    for ep in np.unique(w.episode):
        m = w.episode == ep
        rec: dict[str, Any] = {"episode": int(ep), "n_windows": int(m.sum())}
        first = int(
            ds.offsets[int(np.flatnonzero(ds.columns["episode"][ds.offsets[:-1]] == ep)[0])]
        )
        for f in ("period", "cloud"):
            rec[f] = int(ds.columns[f][first])
        for f in ("start_cte_m", "start_he_deg"):
            rec[f] = float(ds.columns[f][first])
        for q in violation_quantiles(options.quantiles):
            # Higher quantiles alarm more: miss less, false-alarm more.
            miss = rng.random(int(m.sum())) < quality * (1.0 - q) * 2.0
            false = rng.random(int(m.sum())) < quality * q * 0.1
            pred = np.where(actual[m], ~miss, false)
            c = (
                int(np.sum(pred & actual[m])),
                int(np.sum(pred & ~actual[m])),
                int(np.sum(~pred & actual[m])),
            )
            rec.update({f"tp_{qkey(q)}": c[0], f"fp_{qkey(q)}": c[1], f"fn_{qkey(q)}": c[2]})
            totals[qkey(q)] = [a + b for a, b in zip(totals[qkey(q)], c, strict=True)]
        scenarios.append(rec)
    for q, (tp, fp, fn) in totals.items():
        p = tp / (tp + fp) if tp + fp else float("nan")
        r = tp / (tp + fn) if tp + fn else float("nan")
        f3 = 10 * p * r / (9 * p + r) if tp else 0.0
        row.update({f"tp_{q}": tp, f"fp_{q}": fp, f"fn_{q}": fn, f"precision_{q}": p,
                    f"recall_{q}": r, f"f3_{q}": f3})  # fmt: skip
    row.update(
        lead_time_s=float(trial.horizon),
        n_windows=len(w),
        model_mb=0.1 * (1 + list(_QUALITY).index(trial.model)),
        epochs_run=1,
        best_epoch=1,
        train_s=0.0,
        latency_ms_mean=1.0 + rng.random(),
        latency_ms_p99=2.0,
        peak_inference_mb=1.0,
        device="synthetic",
    )
    return TrialResult(
        trial.trial_id, trial.fingerprint(), row, tuple(scenarios if part is Part.TEST else ())
    )


def slow_synthetic_trial(trial: Trial, dataset_arg: Any, options: TrialOptions) -> TrialResult:
    time.sleep(0.3)
    return synthetic_trial(trial, dataset_arg, options)
