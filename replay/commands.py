"""Subcommands this room contributes to the `companion` CLI (see companion/cli.py).

``companion replay FILE [FILE ...] [--report DIR] [--model PATH ...] [--quantile Q]
[--speed X] [--config YAML]``: replay logs through the monitor core, score the warnings against
the log's own ground truth, and (with ``--report``) write summary.json, timeline.png,
monitor.mcap and the effective config. Prints the (aggregate) summary as one JSON object.
"""

import argparse


def add_commands(parser: argparse.ArgumentParser, sub: argparse._SubParsersAction) -> None:
    """Register this room's subcommands on ``sub`` (top-level options on ``parser``)."""
    p = sub.add_parser(
        "replay",
        help="replay tlog/MCAP logs through the monitor core and score its warnings",
        description="Replay recorded logs through the same core the live monitor runs.",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help=".tlog or .mcap MAVLink logs")
    p.add_argument(
        "--report",
        metavar="DIR",
        help="write summary.json, timeline.png, monitor.mcap and config.yaml here "
        "(several files: one aggregate summary.json plus one folder per file)",
    )
    p.add_argument(
        "--model",
        action="extend",
        nargs="+",
        metavar="PATH",
        default=None,
        help="model artifact, default:cte / default:he, or analytic:cte / analytic:he "
        "(test-only trend forecaster); one per requirement (--model A B or --model A --model B); "
        "default: the config's",
    )
    p.add_argument("--quantile", type=float, help="decision quantile (default: the config's)")
    p.add_argument(
        "--speed",
        type=float,
        help="real-time factor (1 = the log's own pace); default: as fast as possible",
    )
    p.add_argument("--config", metavar="YAML", help="monitor.yaml (default: built-in defaults)")
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads for the forecasters (default 1: more threads oversubscribe a "
        "shared CPU and slow replays down many times)",
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar (default: when stderr is a terminal)",
    )
    p.set_defaults(func=_replay)


def _replay(args: argparse.Namespace) -> int:
    import json

    from replay.report import json_ready
    from replay.run import load_forecasters, replay_config, run_replay

    cfg = replay_config(args.config, args.quantile)
    specs = list(args.model or ()) + [cfg.requirement(r).model for r in cfg.enabled_requirements]
    if any(not s.startswith("analytic:") for s in specs):
        # before loading: model loading is slow with oversubscribed threads too
        from models.runtime import set_threads

        set_threads(args.threads)
    forecasters = load_forecasters(cfg, args.model)
    summary = run_replay(
        args.files, cfg, forecasters, report=args.report, speed=args.speed, progress=args.progress
    )
    print(json.dumps(json_ready(summary), allow_nan=False))
    return 0
