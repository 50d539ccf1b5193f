"""The study pipeline: dataset, hp stage, selection, final stage, CSVs, tables.

Layout of a study folder ``DIR``::

    DIR/config.yaml          effective configuration (what ran)
    DIR/dataset.parquet      when the config asks for a generated dataset
    DIR/trials/<id>.json     one finished trial: fingerprint, metrics row, per-scenario counts
    DIR/hp_results.csv       stage hp rows (validation)
    DIR/best_hparams.json    chosen hyper-parameters per (model, target, tuning window)
    DIR/refit_epochs.json    with refit: true, the fixed epochs of the train+val refit
    DIR/results.csv          stage final rows (test), one per run
    DIR/per_scenario.csv     per-scenario confusion counts of the final runs (for explain)
    DIR/tables.md            the study's tables (see tables.py), plots beside it

Resumable: a trial whose JSON exists with the same fingerprint is not run again, so a killed
study restarted with the same command continues where it stopped. Trial JSON files are written
atomically by this (the driver) process as results arrive, whatever the backend.
"""

from __future__ import annotations

import csv
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from study.backends import make_backend
from study.errors import StudyError
from study.grid import StudyConfig, Trial, final_trials, hp_trials
from study.hpsearch import candidates_for, refit_epochs, select_best
from study.trial import (
    MEASURED_COLUMNS,
    TrialOptions,
    TrialResult,
    execute_trial,
    row_columns,
    scenario_columns,
)

TrialFn = Callable[[Trial, Any, TrialOptions], TrialResult]


@dataclass(frozen=True)
class StudyOutcome:
    """What a study run produced. Counts are of trials in this invocation."""

    out_dir: Path
    hp_trials: int
    final_trials: int
    ran: int
    skipped: int
    wall_s: float
    tables_path: Path | None


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(text)
    tmp.replace(path)


def _load_done(trial_dir: Path, trials: Sequence[Trial]) -> dict[str, TrialResult]:
    """Finished trials whose stored fingerprint matches; unreadable or stale files are ignored."""
    done: dict[str, TrialResult] = {}
    for t in trials:
        p = trial_dir / f"{t.trial_id}.json"
        if not p.is_file():
            continue
        try:
            res = TrialResult.from_json(json.loads(p.read_text()))
        except (ValueError, KeyError, TypeError):
            continue  # a half-written or foreign file: run the trial again
        if res.fingerprint == t.fingerprint():
            done[t.trial_id] = res
    return done


def run_trials(
    trials: Sequence[Trial],
    out_dir: Path,
    backend,
    dataset_arg: Any,
    options: TrialOptions,
    trial_fn: TrialFn = execute_trial,
    progress: bool = True,
    desc: str = "trials",
) -> tuple[list[TrialResult], int]:
    """Run the unfinished ``trials`` on ``backend``; return (all results in trial order, ran)."""
    from tqdm import tqdm

    trial_dir = out_dir / "trials"
    trial_dir.mkdir(parents=True, exist_ok=True)
    done = _load_done(trial_dir, trials)
    todo = [t for t in trials if t.trial_id not in done]
    bar = tqdm(total=len(trials), initial=len(done), desc=desc, unit="trial", disable=not progress)
    try:
        for i, res in backend.run(trial_fn, [(t, dataset_arg, options) for t in todo]):
            t = todo[i]
            if res.fingerprint != t.fingerprint():
                raise StudyError(f"trial {t.trial_id}: result does not belong to this trial")
            _atomic_write(trial_dir / f"{t.trial_id}.json", json.dumps(res.to_json()))
            done[t.trial_id] = res
            bar.update(1)
    finally:
        bar.close()
    return [done[t.trial_id] for t in trials], len(todo)


def write_rows_csv(path: Path, results: Sequence[TrialResult], quantiles: Sequence[float]) -> None:
    cols = row_columns(quantiles)
    lines = [dict(r.row) for r in results]
    _write_csv(path, cols, lines)


def write_scenarios_csv(path: Path, results: Sequence[TrialResult]) -> None:
    lines = []
    for r in results:
        for s in r.scenarios:
            lines.append({**r.identity(), **s})
    _write_csv(path, scenario_columns(), lines)


def _write_csv(path: Path, cols: Sequence[str], rows: Sequence[dict]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(cols), extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow(row)
    tmp.replace(path)


def _effective_config(config: StudyConfig, dataset_path: Path, backend: str) -> dict:
    src = dict(config.source)
    src["_effective"] = {
        "dataset_path": str(dataset_path),
        "backend": backend,
        "reference": {"h": config.reference[0], "cm": config.reference[1]},
        "windows": [list(w) for w in config.windows],
    }
    return src


def resolve_dataset(config: StudyConfig, out_dir: Path, config_dir: Path | None = None) -> Path:
    """The dataset file: the configured path, or one generated once into ``out_dir``."""
    if config.dataset.path is not None:
        p = Path(config.dataset.path)
        if not p.is_absolute() and not p.exists() and config_dir is not None:
            p = config_dir / p
        if not p.is_file():
            raise StudyError(f"dataset.path: file not found: {config.dataset.path}")
        return p
    target = out_dir / "dataset.parquet"
    if not target.is_file():
        from models.dataset import save_dataset
        from sim.generate import generate_dataset

        # One process: the study's own workers are the parallelism; deterministic for the seed.
        ds = generate_dataset(
            config.dataset.scenarios, config.dataset.seed, workers=1, progress=False
        )
        save_dataset(ds, target)
    return target


def _gpus_per_task(config: StudyConfig, workers: int | None) -> float:
    """GPU share a Ray task reserves: Ray hides GPUs from tasks that reserve none, so a study
    that may use CUDA must ask; ``workers`` trials then share one GPU."""
    if config.device == "cpu":
        return 0.0
    if config.device == "auto":
        import torch

        if not torch.cuda.is_available():
            return 0.0
    return 1.0 / max(1, workers or 1)


def run_study(
    config: StudyConfig,
    out_dir: str | Path,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    trial_fn: TrialFn | None = None,
    progress: bool = True,
    config_dir: Path | None = None,
    write_tables: bool = True,
) -> StudyOutcome:
    """Run (or resume) the whole study into ``out_dir``; see the module docstring for files.

    ``trial_fn`` (default ``trial.execute_trial``) must be a picklable top-level function for
    the process-pool and Ray backends.
    """
    import yaml

    from models.dataset import load_dataset
    from models.windowing import fingerprint

    trial_fn = trial_fn or execute_trial  # looked up per call: tests substitute a stand-in
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ds_path = resolve_dataset(config, out, config_dir)
    dataset_fp = fingerprint(load_dataset(ds_path))
    (out / "config.yaml").write_text(
        yaml.safe_dump(_effective_config(config, ds_path, backend), sort_keys=False)
    )
    options = TrialOptions(
        dataset_fingerprint=dataset_fp,
        device=config.device,
        latency_windows=config.latency_windows,
        eval_max_episodes=config.eval_max_episodes,
    )
    be = make_backend(backend, workers, address, gpus_per_task=_gpus_per_task(config, workers))
    ran = 0
    try:
        dataset_arg = be.share_file(ds_path)
        cands = candidates_for(config)
        hp = hp_trials(config, cands)
        hp_res, n = run_trials(hp, out, be, dataset_arg, options, trial_fn, progress, "hp search")
        ran += n
        write_rows_csv(out / "hp_results.csv", hp_res, options.quantiles)
        best = select_best(config, cands, [r.row for r in hp_res])
        _atomic_write(
            out / "best_hparams.json",
            json.dumps(
                [
                    {"model": k[0], "target": k[1], "horizon": k[2], "context_multiplier": k[3],
                     "hparams": dict(v)}
                    for k, v in sorted(best.items())
                ],
                indent=2,
            ),
        )  # fmt: skip
        epochs = refit_epochs(best, cands, [r.row for r in hp_res]) if config.refit else None
        if epochs is not None:
            _atomic_write(
                out / "refit_epochs.json",
                json.dumps([{"group": "/".join(map(str, k)), "epochs": v}
                            for k, v in sorted(epochs.items())], indent=2),
            )  # fmt: skip
        final = final_trials(config, best, epochs)
        fin_res, n = run_trials(final, out, be, dataset_arg, options, trial_fn, progress, "final")
        ran += n
    finally:
        be.close()
    write_rows_csv(out / "results.csv", fin_res, options.quantiles)
    write_scenarios_csv(out / "per_scenario.csv", fin_res)
    tables_path = None
    if write_tables:
        from study.tables import write_tables

        tables_path = write_tables(out, config)
    return StudyOutcome(
        out_dir=out,
        hp_trials=len(hp),
        final_trials=len(final),
        ran=ran,
        skipped=len(hp) + len(final) - ran,
        wall_s=time.perf_counter() - t0,
        tables_path=tables_path,
    )


__all__ = ["MEASURED_COLUMNS", "StudyOutcome", "run_study", "run_trials", "resolve_dataset"]
