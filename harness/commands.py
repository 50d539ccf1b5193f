"""This room's part of the `companion` CLI (see cli/main.py).

``companion demo [--seed S] [--speedup X] [--json] [--no-action] [--plot out.png]``: the
emulator and the monitor together on loopback, on a scenario that goes wrong.
"""

from __future__ import annotations

import argparse

from companion.commands import common_monitor_options, load_config_arg


def add_commands(parser: argparse.ArgumentParser, sub: argparse._SubParsersAction) -> None:
    """Register ``demo`` on ``sub``."""
    d = sub.add_parser("demo", help="emulator + monitor on loopback, on a scenario that goes wrong")
    d.add_argument(
        "--seed", type=int, default=None, help="scenario seed (default: a violating one)"
    )
    d.add_argument(
        "--speedup", type=float, default=None, help="simulated s per wall s (default 2.5)"
    )
    d.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    d.add_argument("--plot", metavar="OUT.png", help="plot file (default demo.png)")
    d.add_argument(
        "--profile",
        choices=("ardupilot-plane", "ardupilot-rover"),
        default=None,
        help="autopilot the emulator imitates, with its default action (default: "
        "ardupilot-rover, HOLD; ardupilot-plane: MANUAL with a simulated pilot)",
    )
    d.add_argument("--port", type=int, default=0, help="UDP port on 127.0.0.1 (default: free)")
    d.add_argument("--log", metavar="OUT.jsonl", help="JSONL cycle log of the monitor")
    d.add_argument("--duration", type=float, default=None, help="simulated seconds to run")
    common_monitor_options(d, prefix="")
    d.set_defaults(func=_demo)


def _demo(args: argparse.Namespace) -> int:
    import json

    from harness.demo import DemoOptions, run_demo

    cfg = load_config_arg(args.config)
    if not args.test_forecaster:
        from models.threads import set_threads

        # One thread: torch's default (all cores) oversubscribes a shared CPU, and a forecast
        # that takes longer than dt / speed-up breaks the monitor's windows.
        set_threads(1)
    opts = DemoOptions(
        seed=args.seed,
        speedup=args.speedup,
        action_enabled=not args.no_action,
        profile=args.profile,
        port=args.port,
        plot=args.plot or "demo.png",
        log=args.log,
        duration_s=args.duration,
        test_forecaster=args.test_forecaster,
        live_lines=not args.json,
    )
    result = run_demo(cfg, opts)
    if args.json:
        print(json.dumps(result.to_json_dict()), flush=True)
    else:
        for line in result.summary_lines():
            print(line, flush=True)
    return 0
