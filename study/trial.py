"""One trial: train a forecaster with the trial's hyper-parameters, evaluate it, measure it.

Stage ``hp`` trains and scores the validation part (the model's own loss, the selection
criterion, plus q-Risk); stage ``final`` scores the test part (rolling windows) with
``models.evaluate``, then measures single-window latency, model memory and peak inference
memory, and counts per-scenario confusion for ``explain``.

Refit: with ``refit: true`` in the study config (the paper's protocol) the final stage's
trials carry ``fit_on_train_val=True`` and a fixed ``epochs`` (the selected candidate's median
best epoch in the hp stage, see ``grid.final_trials``) in their ``training`` overrides, so
``models.train.train`` fits on training + validation with no early stopping; their
``val_loss`` is then in-sample. With ``refit: false`` every final run is fitted like the hp
runs (train part, early stopping on validation), with its own seed. Training and evaluation are the forecasters' own library functions
(``models.train.train``, ``models.evaluate.evaluate``): the study adds no metric of its own
except the per-scenario breakdown, computed with the same rule (max over the horizon of the
q-quantile >= 0 against max of the actual metric >= 0).

``execute_trial`` is a top-level function of picklable arguments so every backend can ship it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from models.api import QUANTILES
from study.grid import Trial
from study.measure import device_of, latency_ms, measured, model_memory_mb
from study.schema import (
    IDENTITY_COLUMNS,
    MEASURED_COLUMNS,
    qkey,
    row_columns,
    scenario_columns,
    violation_quantiles,
)

__all__ = [
    "MEASURED_COLUMNS",
    "TrialOptions",
    "TrialResult",
    "execute_trial",
    "row_columns",
    "scenario_columns",
]

# Study hyper-parameter names that are TrainConfig fields; the others are ModelParams fields.
TRAIN_FIELDS = ("lr", "grad_clip", "batch_size")
# TrainConfig fields the study sets itself from the trial (not from the config's training:).
RESERVED_FIELDS = {
    "kind", "target", "horizon", "context_multiplier", "seed", "device", "progress",
    "num_threads", "params", "extra",
}  # fmt: skip


@dataclass(frozen=True)
class TrialOptions:
    """Settings shared by every trial of a study run (not part of a trial's identity except
    through the dataset fingerprint, which every trial checks)."""

    dataset_fingerprint: str
    device: str = "cpu"
    latency_windows: int = 200
    quantiles: tuple[float, ...] = QUANTILES
    # Score only the first N test (final) / validation (hp q-Risk) episodes; None: all.
    # For CPU budgets (DeepAR's sampled forecasts dominate); the same episodes for every model.
    eval_max_episodes: int | None = None


@dataclass(frozen=True)
class TrialResult:
    """A finished trial: ``row`` keyed by ``schema.row_columns``; ``scenarios`` one mapping per
    test episode keyed by ``schema.scenario_columns`` minus the identity columns."""

    trial_id: str
    fingerprint: str
    row: dict = field(hash=False)
    scenarios: tuple[dict, ...] = field(default=(), hash=False)

    def identity(self) -> dict:
        return {k: self.row[k] for k in IDENTITY_COLUMNS}

    def to_json(self) -> dict:
        return {
            "trial_id": self.trial_id,
            "fingerprint": self.fingerprint,
            "row": self.row,
            "scenarios": list(self.scenarios),
        }

    @classmethod
    def from_json(cls, d: dict) -> TrialResult:
        return cls(d["trial_id"], d["fingerprint"], dict(d["row"]), tuple(d["scenarios"]))


_DATASET_CACHE: dict[str, Any] = {}


def load_shared_dataset(arg: Any, fingerprint: str):
    """The dataset behind a backend's ``share_file`` argument (a path or the file's bytes),
    loaded once per worker process and checked against the study's fingerprint."""
    from models.dataset import load_dataset
    from models.windowing import fingerprint as fp_of

    if fingerprint in _DATASET_CACHE:
        return _DATASET_CACHE[fingerprint]
    if isinstance(arg, bytes | bytearray | memoryview):
        import tempfile
        from pathlib import Path

        with tempfile.TemporaryDirectory() as tmp:
            p = Path(tmp) / "dataset.parquet"
            p.write_bytes(bytes(arg))
            ds = load_dataset(p)
    else:
        ds = load_dataset(arg)
    found = fp_of(ds)
    if found != fingerprint:
        from study.errors import StudyError

        raise StudyError(f"dataset fingerprint: expected {fingerprint}, found {found}")
    _DATASET_CACHE.clear()  # one study, one dataset: do not let a worker hoard old ones
    _DATASET_CACHE[fingerprint] = ds
    return ds


def build_train_config(trial: Trial, device: str):
    """TrainConfig for ``trial``: the paper's optimiser settings for the kind, overridden by the
    study's ``training`` section and the trial's hyper-parameters."""
    from models.config import PRESETS, TrainConfig

    training = dict(trial.training)
    hp = dict(trial.hparams)
    preset = str(training.get("preset", "paper"))
    param_names = {f.name for f in fields(PRESETS[trial.model][preset])}
    params_over = {k: v for k, v in {**training, **hp}.items() if k in param_names}
    cfg_over = {k: v for k, v in training.items() if k not in param_names}
    cfg_over.update({k: v for k, v in hp.items() if k in TRAIN_FIELDS})
    unknown = set(hp) - set(TRAIN_FIELDS) - param_names
    if unknown:
        from study.errors import StudyConfigError

        raise StudyConfigError(
            f"hpsearch.space.{trial.model}: unknown hyper-parameter(s) {sorted(unknown)}; expected "
            f"{sorted({*TRAIN_FIELDS, *param_names})}"
        )
    settable = {f.name for f in fields(TrainConfig)} - RESERVED_FIELDS
    bad = set(cfg_over) - settable
    if bad:
        from study.errors import StudyConfigError

        raise StudyConfigError(
            f"training: unknown or reserved key(s) {sorted(bad)}; expected some of "
            f"{sorted(settable | param_names)}"
        )
    if "cell" in params_over:
        params_over["cell"] = str(params_over["cell"]).lower()
    params = replace(PRESETS[trial.model][preset], **params_over)
    return TrainConfig.paper(
        trial.model,
        trial.target,
        horizon=trial.horizon,
        context_multiplier=trial.context_multiplier,
        seed=trial.seed,
        device=device,
        progress=False,
        num_threads=1,
        params=params,
        **cfg_over,
    )


def _predict_all(forecaster, windows) -> np.ndarray:
    """Forecast every window in one call, as ``models.evaluate`` does; shape (N, h, Q)."""
    return forecaster.predict_batch(windows.batch())


def per_scenario_counts(windows, pred: np.ndarray, dataset, quantiles) -> list[dict]:
    """Confusion counts per episode of the scored part, for each violation quantile."""
    actual = windows.y_future.max(axis=1) >= 0.0
    episodes = np.unique(windows.episode)
    static = dataset.static()
    ep_ids = dataset.columns["episode"][dataset.offsets[:-1]]
    where = {int(e): i for i, e in enumerate(ep_ids)}
    out = []
    qi = {q: i for i, q in enumerate(quantiles)}
    for ep in episodes:
        m = windows.episode == ep
        i = where[int(ep)]
        rec = {
            "episode": int(ep),
            "period": int(static["period"][i]),
            "cloud": int(static["cloud"][i]),
            "start_cte_m": float(static["start_cte_m"][i]),
            "start_he_deg": float(static["start_he_deg"][i]),
            "n_windows": int(m.sum()),
        }
        for q in violation_quantiles(quantiles):
            predicted = pred[m, :, qi[q]].max(axis=1) >= 0.0
            a = actual[m]
            rec[f"tp_{qkey(q)}"] = int(np.sum(predicted & a))
            rec[f"fp_{qkey(q)}"] = int(np.sum(predicted & ~a))
            rec[f"fn_{qkey(q)}"] = int(np.sum(~predicted & a))
        out.append(rec)
    return out


def _finite(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return math.nan
    return v if math.isfinite(v) else math.nan


def execute_trial(trial: Trial, dataset_arg: Any, options: TrialOptions) -> TrialResult:
    """Train, evaluate and measure one trial; deterministic in everything but MEASURED_COLUMNS.

    A model error (e.g. a window longer than the dataset's episodes) becomes a TrialError that
    names the trial; finished trials stay on disk, so fixing the config and rerunning resumes.
    """
    from models.errors import ModelError
    from study.errors import StudyError, TrialError

    try:
        return _execute(trial, dataset_arg, options)
    except StudyError:
        raise
    except ModelError as exc:
        raise TrialError(f"trial {trial.trial_id}: {exc}") from None


def _execute(trial: Trial, dataset_arg: Any, options: TrialOptions) -> TrialResult:
    import torch

    from models.evaluate import evaluate
    from models.metrics import q_risk
    from models.train import train
    from models.windowing import Part, make_windows

    torch.set_num_threads(1)
    dataset = load_shared_dataset(dataset_arg, options.dataset_fingerprint)
    config = build_train_config(trial, options.device)
    final = trial.stage == "final"
    # Final trials of a refit study carry fit_on_train_val + a fixed epoch count (see grid).
    result = train(config, dataset)
    forecaster = result.forecaster
    spec = forecaster.spec

    row: dict[str, Any] = {k: getattr(trial, k) for k in IDENTITY_COLUMNS if k != "trial_id"}
    row["trial_id"] = trial.trial_id
    row["hparams"] = json.dumps(dict(trial.hparams), sort_keys=True)
    # Selection criterion: the model's own loss on the validation part at its best epoch.
    row["val_loss"] = _finite(min(e.val_loss for e in result.history))
    row["epochs_run"] = len(result.history)
    row["best_epoch"] = int(result.best_epoch)
    row["train_s"] = float(result.train_seconds)
    row["device"] = device_of(forecaster)
    row["model_mb"] = model_memory_mb(forecaster)
    scenarios: list[dict] = []
    k, h = spec.context_length, spec.horizon
    if final:
        _reseed(forecaster)
        recorder = _Recording(forecaster)
        n_ep = options.eval_max_episodes
        report = evaluate(recorder, dataset, seed=trial.seed, max_episodes=n_ep).to_dict()
        for q in options.quantiles:
            row[f"qrisk_{qkey(q)}"] = _finite(report["q_risk"].get(qkey(q)))
        for q in violation_quantiles(options.quantiles):
            v = report["violation"].get(qkey(q), {})
            for m in ("tp", "fp", "fn", "precision", "recall", "f3"):
                row[f"{m}_{qkey(q)}"] = _finite(v.get(m))
        row["lead_time_s"] = _finite(report.get("lead_time_s"))
        windows = _first_episodes(make_windows(dataset, spec.schema, k, h, Part.TEST), n_ep)
        row["n_windows"] = len(windows)
        # The very predictions evaluate scored (recorded, not recomputed: DeepAR's sampling is
        # the costly part), so per-scenario counts sum to the report's totals.
        pred = recorder.predictions_for(windows)
        row["peak_inference_mb"] = recorder.peak_mb
        scenarios = per_scenario_counts(windows, pred, dataset, spec.quantiles)
        row["latency_ms_mean"], row["latency_ms_p99"] = latency_ms(
            forecaster, windows, options.latency_windows
        )
    else:
        # Validation part: q-Risk with the study's metric, so hp_results.csv shows accuracy too.
        windows = make_windows(dataset, spec.schema, k, h, Part.VAL)
        windows = _first_episodes(windows, options.eval_max_episodes)
        row["n_windows"] = len(windows)
        _reseed(forecaster)
        pred = _predict_all(forecaster, windows)
        for i, q in enumerate(spec.quantiles):
            if q in options.quantiles:
                row[f"qrisk_{qkey(q)}"] = _finite(q_risk(windows.y_future, pred[:, :, i], q))
        row["peak_inference_mb"] = row["latency_ms_mean"] = row["latency_ms_p99"] = math.nan
    return TrialResult(trial.trial_id, trial.fingerprint(), row, tuple(scenarios))


class _Recording:
    """A Forecaster that forwards to ``inner`` and keeps the last batch it forecast, with the
    peak memory growth of that call (see ``_measured``)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.spec = inner.spec
        self.module = inner.module
        self.peak_mb = math.nan
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    def predict(self, window):
        return self.inner.predict(window)

    def predict_batch(self, batch):
        pred, self.peak_mb = measured(self.inner, lambda: self.inner.predict_batch(batch))
        self._last = (np.asarray(batch.y_past), pred)
        return pred

    def predictions_for(self, windows) -> np.ndarray:
        """The recorded (N, h, Q) forecast of ``windows``; StudyError if evaluate forecast
        something else (the contract this relies on changed)."""
        from study.errors import StudyError

        if self._last is None or not np.array_equal(self._last[0], windows.y_past):
            raise StudyError("evaluate did not forecast the test windows in windowing order")
        return self._last[1]


def _first_episodes(windows, n: int | None):
    """The windows of the first ``n`` episodes (in id order), as ``models.evaluate`` keeps."""
    if n is None:
        return windows
    keep = np.unique(windows.episode)[:n]
    return windows.subset(np.flatnonzero(np.isin(windows.episode, keep)))


def _reseed(forecaster) -> None:
    """Restart the noise stream of a ``TorchForecaster`` (only DeepAR draws from it)."""
    forecaster.reseed()
