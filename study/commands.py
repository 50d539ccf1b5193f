"""`companion study` and `companion explain` (registered by cli/main.py's COMMAND_MODULES).

Heavy imports (torch, ray, scikit-learn) happen inside the handlers.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _positive(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, found {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, found {text!r}")
    return n


def _quantile(text: str) -> float:
    try:
        q = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a quantile in [0.5, 1), found {text!r}"
        ) from None
    if not 0.5 <= q < 1.0:
        raise argparse.ArgumentTypeError(f"expected a quantile in [0.5, 1), found {text!r}")
    return q


def add_study_commands(parser: argparse.ArgumentParser, sub: argparse._SubParsersAction) -> None:
    """Register ``study`` and ``explain`` on ``sub``; a second call is a no-op."""
    if "study" in sub.choices:
        return
    p = sub.add_parser(
        "study",
        help="run the paper's evaluation protocol (RQ1-RQ4) from a study config",
        description="Hyper-parameter search, repetitions, statistics and tables; resumable.",
    )
    p.add_argument("--config", required=True, type=Path, help="configs/study_*.yaml")
    p.add_argument(
        "--out", required=True, type=Path, help="study folder (created; reused to resume)"
    )
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start one here)")
    p.add_argument("--workers", type=_positive, default=None,
                   help="parallel trials (local: processes, default 1 = in this process; ray: CPUs)")  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--dry-run", action="store_true",
                   help="print the number of trials per stage and model as JSON; run nothing")  # fmt: skip
    p.set_defaults(func=_study)

    e = sub.add_parser(
        "explain",
        help="regression tree of per-scenario F3 over the scenario parameters",
        description="Grid search (depth, min samples per leaf) with 10-fold CV; R^2 and rules.",
    )
    e.add_argument("--results", required=True, type=Path, help="a finished study folder")
    e.add_argument("--model", choices=("tft", "mqcnn", "seq2seq", "deepar"), default=None)
    e.add_argument("--target", choices=("cte", "he"), default="cte")
    e.add_argument("--horizon", type=_positive, default=None)
    e.add_argument("--context-multiplier", type=_positive, default=None)
    e.add_argument("--quantile", type=_quantile, default=0.995)
    e.add_argument("--top", type=_positive, default=3, help="how many lowest-F3 leaves to print")
    e.set_defaults(func=_explain)


add_commands = add_study_commands


def _study(args: argparse.Namespace) -> int:
    from study.grid import load_config
    from study.runner import run_study

    config = load_config(args.config)
    if args.dry_run:
        sys.stdout.write(json.dumps(plan(config)) + "\n")
        return 0
    outcome = run_study(
        config,
        args.out,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        progress=not args.no_progress,
        config_dir=args.config.resolve().parent,
    )
    sys.stdout.write(
        f"study {config.name}: {outcome.hp_trials} hp trials, {outcome.final_trials} final trials "
        f"({outcome.ran} run now, {outcome.skipped} already done) in {outcome.wall_s:.1f} s\n"
        f"tables: {outcome.tables_path}\n"
    )
    return 0


def plan(config) -> dict:
    """Trial counts of a study (the final stage's count does not depend on the hp results)."""
    from collections import Counter

    from study.grid import final_trials, hp_trials
    from study.hpsearch import candidates_for, select_best

    cands = candidates_for(config)
    hp = hp_trials(config, cands)
    final = final_trials(config, select_best(config, cands, []))
    return {
        "study": config.name,
        "hp_trials": len(hp),
        "final_trials": len(final),
        "candidates": {m: len(v) for m, v in cands.items()},
        "hp_trials_per_model": dict(Counter(t.model for t in hp)),
        "final_trials_per_model": dict(Counter(t.model for t in final)),
    }


def _explain(args: argparse.Namespace) -> int:
    from study.explain import explain_results

    exp = explain_results(
        args.results,
        model=args.model,
        target=args.target,
        horizon=args.horizon,
        cm=args.context_multiplier,
        quantile=args.quantile,
    )
    sys.stdout.write(exp.format(args.top) + "\n")
    return 0
