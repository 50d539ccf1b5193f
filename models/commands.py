"""Subcommands this room contributes to the `companion` CLI (see cli/main.py).

- ``companion train --model KIND --target {cte,he} --data PATH --horizon 3
  --context-multiplier 3 --out PATH [--epochs --batch-size --lr --grad-clip --preset --seed ...]``
- ``companion evaluate --model PATH|default:cte|default:he --data PATH --json`` (no torch)
- ``companion model convert OLD.pt NEW.npz``: a version-1 (torch) artifact as version 2
- ``companion model info PATH``: an artifact's metadata as JSON (no torch)

Training needs torch (``pip install 'companion-monitor[train]'``); without it ``train`` says so
in one line.
- ``companion calibrate --model PATH --data CAL.parquet --out PATH [--part test|all]``
  (split-conformal calibration, models/calibration.py, stored in the artifact)
"""

from __future__ import annotations

import argparse

KINDS = ("tft", "mqcnn", "seq2seq", "deepar")


def add_commands(parser: argparse.ArgumentParser, sub: argparse._SubParsersAction) -> None:
    """Register this room's subcommands on ``sub`` (top-level options on ``parser``)."""
    p = sub.add_parser("train", help="train a forecaster on a dataset and write its artifact")
    p.add_argument("--model", required=True, choices=KINDS, help="model kind")
    p.add_argument("--target", required=True, choices=("cte", "he"), help="safety requirement")
    p.add_argument("--data", required=True, help="dataset Parquet file")
    p.add_argument("--horizon", type=int, default=3, help="forecast horizon h, steps")
    p.add_argument("--context-multiplier", type=int, default=3, help="cm: context k = cm * h")
    p.add_argument("--out", required=True, help="artifact path to write (.npz)")
    p.add_argument("--epochs", type=int, default=None, help="maximum epochs (default 20)")
    p.add_argument("--batch-size", type=int, default=None, help="default: the study's choice")
    p.add_argument("--lr", type=float, default=None, help="Adam learning rate")
    p.add_argument("--grad-clip", type=float, default=None, help="gradient-norm clip")
    p.add_argument(
        "--preset", default="paper", choices=("paper", "medium", "small", "tiny"), help="model size"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--patience", type=int, default=None, help="early-stopping patience, epochs")
    p.add_argument(
        "--lr-decay-patience",
        type=int,
        default=None,
        help="halve the learning rate after this many epochs without improvement (0: off)",
    )
    p.add_argument("--max-train-windows", type=int, default=None, help="subsample training windows")
    p.add_argument("--steps-per-epoch", type=int, default=None, help="batches per epoch")
    p.add_argument("--max-minutes", type=float, default=None, help="wall-clock training budget")
    p.add_argument("--max-val-windows", type=int, default=20000, help="subsample validation")
    p.add_argument(
        "--y-noise-std", type=float, default=0.0, help="noise on past metric, target units"
    )
    p.add_argument(
        "--past-real",
        default=None,
        help="comma-separated past inputs (default: cte_est_m,he_est_deg): dataset columns or "
        "the derived inputs of models.api.DERIVED_PAST_REAL: he_out_deg, cte_est_out_m, "
        "he_est_out_deg (oriented toward the nearer edge), he_est_hdg_deg, cte_est_hdg_m, "
        "cte_hdg_m (oriented toward the heading limit the nose is nearer)",
    )
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda", "auto"))
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument(
        "--eval-data", default=None, help="also evaluate on this dataset, write OUT.eval.json"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_train)

    e = sub.add_parser("evaluate", help="score a forecaster on a dataset's test part")
    e.add_argument("--model", required=True, help="artifact path, default:cte or default:he")
    e.add_argument("--data", required=True, help="dataset Parquet file")
    e.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    e.add_argument("--y-noise-std", type=float, default=0.0, help="noise on past metric (ablation)")
    e.add_argument("--max-episodes", type=int, default=None, help="score only the first N episodes")
    e.add_argument("--samples", type=int, default=None, help="DeepAR sample paths per window")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--threads", type=int, default=None, help="BLAS threads")
    e.set_defaults(func=_evaluate)

    c = sub.add_parser(
        "calibrate",
        help="split-conformal calibration of a model's quantiles on data training never saw",
    )
    c.add_argument("--model", required=True, help="artifact path, default:cte or default:he")
    c.add_argument("--data", required=True, help="calibration dataset (another seed)")
    c.add_argument("--out", required=True, help="artifact to write (the model + calibration)")
    c.add_argument(
        "--part",
        default="test",
        choices=("train", "val", "test", "all"),
        help="which part of each episode supplies the calibration windows (default test: "
        "the same per-episode position as evaluate's scoring)",
    )
    c.add_argument("--samples", type=int, default=None, help="DeepAR sample paths per window")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--threads", type=int, default=1, help="BLAS threads")
    c.set_defaults(func=_calibrate)

    m = sub.add_parser("model", help="model artifact tools: convert, info")
    msub = m.add_subparsers(dest="model_command", required=True, metavar="{convert,info}")
    c = msub.add_parser("convert", help="rewrite a version-1 (torch .pt) artifact as version 2")
    c.add_argument("src", metavar="OLD.pt")
    c.add_argument("dst", metavar="NEW.npz")
    c.set_defaults(func=_convert)
    i = msub.add_parser("info", help="print an artifact's metadata as JSON")
    i.add_argument("path", metavar="MODEL")
    i.set_defaults(func=_info)


def _need_torch(what: str) -> None:
    """One line instead of a traceback where the training engine is not installed."""
    import importlib.util

    if importlib.util.find_spec("torch") is None:
        from models.errors import ModelError

        raise ModelError(
            f"{what} needs torch (the training engine): pip install 'companion-monitor[train]'"
        )


def _train(args: argparse.Namespace) -> int:
    import json
    import sys
    from dataclasses import replace
    from pathlib import Path

    _need_torch("companion train")
    from models.artifact import save
    from models.config import TrainConfig
    from models.dataset import load_dataset
    from models.train import train

    cfg = TrainConfig.paper(
        args.model,
        args.target,
        horizon=args.horizon,
        context_multiplier=args.context_multiplier,
        preset=args.preset,
        seed=args.seed,
        device=args.device,
        y_noise_std=args.y_noise_std,
        past_real=None if args.past_real is None else tuple(args.past_real.split(",")),
        max_train_windows=args.max_train_windows,
        max_val_windows=args.max_val_windows,
        steps_per_epoch=args.steps_per_epoch,
        max_seconds=None if args.max_minutes is None else 60.0 * args.max_minutes,
        num_threads=args.threads,
        progress=not args.quiet,
    )
    overrides = {
        "epochs": args.epochs,
        "batch_size": args.batch_size,
        "lr": args.lr,
        "grad_clip": args.grad_clip,
        "patience": args.patience,
        "lr_decay_patience": args.lr_decay_patience,
    }
    cfg = replace(cfg, **{k: v for k, v in overrides.items() if v is not None})
    dataset = load_dataset(args.data)
    result = train(cfg, dataset)
    out = save(result.forecaster, args.out, extra={"data_path": str(args.data)})
    summary = {
        "out": str(out),
        "best_epoch": result.best_epoch,
        "epochs_run": len(result.history),
        "best_val_loss": round(min(e.val_loss for e in result.history), 6),
        "train_seconds": round(result.train_seconds, 1),
        "n_train_windows": result.n_train_windows,
    }
    if args.eval_data:
        from models.evaluate import evaluate

        report = evaluate(result.forecaster, load_dataset(args.eval_data), seed=args.seed)
        eval_path = Path(out).with_suffix(".eval.json")
        eval_path.write_text(report.to_json() + "\n")
        summary["eval"] = str(eval_path)
    sys.stdout.write(json.dumps(summary) + "\n")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    import sys

    from models.artifact import load, resolve
    from models.dataset import load_dataset
    from models.evaluate import evaluate
    from models.threads import set_threads

    if args.threads:
        set_threads(args.threads)
    forecaster = load(args.model, n_samples=args.samples, seed=args.seed)
    report = evaluate(
        forecaster,
        load_dataset(args.data),
        y_noise_std=args.y_noise_std,
        seed=args.seed,
        max_episodes=args.max_episodes,
        model_info={"path": str(resolve(args.model))},
        data_info={"path": str(args.data)},
    )
    if args.json:
        sys.stdout.write(report.to_json() + "\n")
    else:
        v = report.violation[report.alarm_quantile]
        r = report.baselines["reactive"]
        sys.stdout.write(
            f"{report.model['kind']}/{report.model['target']} on {report.n_windows} test windows: "
            f"q-Risk(0.5)={report.q_risk[0.5]:.4f} q-Risk(0.995)={report.q_risk[0.995]:.4f} "
            f"P={v.precision:.3f} R={v.recall:.3f} F3={v.f3:.3f} lead={v.lead_time_s}s | "
            f"reactive(margin {r.margin}) F3={r.f3:.3f} lead={r.lead_time_s}s\n"
        )
    return 0


def _convert(args: argparse.Namespace) -> int:
    import sys

    from models.artifact import convert, load

    out = convert(args.src, args.dst)
    fc = load(out)  # the new file loads and forecasts, or this is an error
    sys.stdout.write(f"{out}: {fc.spec.kind} {fc.spec.target}, format version 2\n")
    return 0


def _info(args: argparse.Namespace) -> int:
    import json
    import sys

    from models.artifact import read_meta

    sys.stdout.write(json.dumps(read_meta(args.path), indent=1) + "\n")


def _calibrate(args: argparse.Namespace) -> int:
    import json
    import sys

    from models.artifact import load, resolve, save
    from models.calibration import fit
    from models.dataset import load_dataset
    from models.threads import set_threads
    from models.windowing import Part

    set_threads(args.threads)
    forecaster = load(args.model, n_samples=args.samples, seed=args.seed, calibrated=False)
    part = None if args.part == "all" else Part(args.part)
    dataset = load_dataset(args.data)
    cal = fit(
        forecaster,
        dataset,
        part,
        data_info={"path": str(args.data)},
        training_fingerprint=forecaster.meta.get("data_fingerprint"),
    )
    out = save(forecaster, args.out, extra=cal.to_meta_entry())
    meta = cal.to_meta()
    summary = {
        "out": str(out),
        "model": str(resolve(args.model)),
        "calibration": meta["data"],
        "coverage_before": meta["coverage_before"],
        "coverage_after": meta["coverage_after"],
    }
    sys.stdout.write(json.dumps(summary) + "\n")
    return 0
