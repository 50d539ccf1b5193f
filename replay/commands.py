"""Subcommands this room contributes to the `companion` CLI (see cli/main.py).

``companion replay FILE [FILE ...] [--report DIR] [--model PATH ...] [--quantile Q]
[--speed X] [--config YAML]``: replay logs through the monitor core, score the warnings against
the log's own ground truth, and (with ``--report``) write summary.json, timeline.png,
monitor.mcap and the effective config. Prints the (aggregate) summary as one JSON object.

``companion dataset from-logs LOG [LOG ...] --out PATH [--config monitor.yaml]``: a training
dataset from flight logs (``replay.from_logs.run``), in the ``dataset`` group sim/commands.py
registers (cli/main.py registers sim's commands before this room's).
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

    f = _subcommands(sub.choices["dataset"]).add_parser(
        "from-logs", help="build a dataset from flight logs (tlog, MCAP)"
    )
    f.add_argument("logs", nargs="+", metavar="LOG", help="tlog or MCAP files")
    f.add_argument("--out", required=True, help="output Parquet file")
    f.add_argument("--config", default=None, help="monitor.yaml (runway, estimator topics)")
    f.set_defaults(func=_from_logs)


def _subcommands(group: argparse.ArgumentParser) -> argparse._SubParsersAction:
    """The subcommand action of a command group another room registered."""
    return next(a for a in group._actions if isinstance(a, argparse._SubParsersAction))


def _from_logs(args: argparse.Namespace) -> int:
    from replay.from_logs import run

    return run(args)


def _replay(args: argparse.Namespace) -> int:
    import json

    from replay.report import json_ready
    from replay.run import load_forecasters, replay_config, run_replay

    cfg = replay_config(args.config, args.quantile)
    specs = list(args.model or ()) + [cfg.requirement(r).model for r in cfg.enabled_requirements]
    if any(not s.startswith("analytic:") for s in specs):
        # before loading: model loading is slow with oversubscribed threads too
        from models.threads import set_threads

        set_threads(args.threads)
    forecasters = load_forecasters(cfg, args.model)
    summary = run_replay(
        args.files, cfg, forecasters, report=args.report, speed=args.speed, progress=args.progress
    )
    print(json.dumps(json_ready(summary), allow_nan=False))
    return 0
