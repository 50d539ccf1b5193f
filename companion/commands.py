"""This room's part of the `companion` CLI (see cli/main.py).

``companion --conn udp:14550 [--config configs/monitor.yaml] [--log out.jsonl]
[--record out.tlog] [--mcap out.mcap] [--no-action] ...``: the live monitor (top-level
options; no subcommand). Without ``--conn`` and without a subcommand: help, status 2.
(``companion demo`` is harness/commands.py's: it needs the simulator.)
"""

from __future__ import annotations

import argparse
import sys


def add_commands(parser: argparse.ArgumentParser, sub: argparse._SubParsersAction) -> None:
    """Register the live monitor's top-level options on ``parser`` (``sub`` unused)."""
    live = parser.add_argument_group("live monitor (no subcommand)")
    live.add_argument(
        "--conn",
        dest="live_conn",
        metavar="CONN",
        help="run the live monitor on this MAVLink link: udp:14550, udpin:HOST:PORT, "
        "udpout:HOST:PORT, tcp:HOST:PORT, tcpin:PORT, /dev/ttyACM0:57600",
    )
    common_monitor_options(live, prefix="live_")
    live.add_argument(
        "--log", dest="live_log", metavar="OUT.jsonl", help="JSONL log of every cycle"
    )
    live.add_argument(
        "--reset-adaptation",
        dest="live_reset_adaptation",
        action="store_true",
        help="start the decision thresholds' online adaptation afresh instead of continuing "
        "from the state kept beside --log (OUT.adaptation.json)",
    )
    live.add_argument("--record", dest="live_record", metavar="OUT.tlog", help="record a tlog")
    live.add_argument("--mcap", dest="live_mcap", metavar="OUT.mcap", help="record raw MCAP")
    live.add_argument(
        "--sysid",
        dest="live_sysid",
        type=int,
        metavar="ID",
        help="autopilot system id to monitor and command (default: mavlink.autopilot_sysid, "
        "else learnt from the first vehicle heartbeat)",
    )
    live.add_argument(
        "--time-scale",
        dest="live_time_scale",
        metavar="X",
        type=float,
        default=1.0,
        help="driver-clock seconds per wall second: set to the emulator's --speedup when "
        "monitoring a faster-than-real-time simulation (1 with a real autopilot)",
    )
    live.add_argument(
        "--max-seconds", dest="live_max_s", type=float, help="stop after this many wall seconds"
    )
    live.add_argument(
        "--idle-exit",
        dest="live_idle_s",
        type=float,
        metavar="S",
        help="stop when nothing was received for S wall seconds (after the first packet)",
    )
    live.add_argument(
        "--quiet", dest="live_quiet", action="store_true", help="no per-cycle lines, events only"
    )
    live.add_argument(
        "--summary-json", dest="live_summary", metavar="OUT.json", help="write the run summary"
    )
    live.add_argument(
        "--threads",
        dest="live_threads",
        type=int,
        default=1,
        metavar="N",
        help="torch threads for the forecasters (default 1: predictable latency, one core)",
    )
    parser.set_defaults(func=lambda a: _live(a, parser))


def common_monitor_options(p, prefix: str) -> None:
    """--config, --no-action, --test-forecaster (shared with ``companion demo``)."""
    p.add_argument("--config", dest=prefix + "config", metavar="MONITOR.yaml", help="config file")
    p.add_argument(
        "--no-action",
        dest=prefix + "no_action",
        action="store_true",
        help="warnings only: never send the configured mode command",
    )
    p.add_argument(
        "--test-forecaster",
        dest=prefix + "test_forecaster",
        action="store_true",
        help="use the analytic trend forecaster instead of the configured models "
        "(plumbing tests only; not a trained model)",
    )


def load_config_arg(path: str | None):
    from companion.config import default_config, load_config

    return load_config(path) if path else default_config()


def _live(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    if not args.live_conn:
        parser.print_help(sys.stderr)
        return 2
    import signal

    # Handlers first: a SIGTERM during start-up (model loading) must still end cleanly.
    relay = _StopRelay()
    handlers = {sig: signal.signal(sig, relay) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        return _run_live(args, relay)
    finally:
        for sig, h in handlers.items():
            signal.signal(sig, h)


class _StopRelay:
    """Signal handler: remembers a signal until the monitor exists, then stops it."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self.monitor = None

    def __call__(self, signum, _frame) -> None:
        import signal

        name = signal.Signals(signum).name
        if self.reason is None:
            self.reason = name
        if self.monitor is not None:
            self.monitor.stop(name)

    def attach(self, monitor) -> None:
        self.monitor = monitor
        if self.reason is not None:
            monitor.stop(self.reason)


def _persist_adaptation(core, forecasters, log_path, args):
    """Continue the adaptation from the state beside the log (unless --reset-adaptation);
    returns the function that writes it back."""
    from companion.adaptation_store import load_states, model_identity, save_states, state_path
    from companion.errors import CompanionError

    path = state_path(log_path)
    ids = {req: model_identity(f) for req, f in forecasters.items()}
    if not args.live_reset_adaptation:
        states = load_states(path, ids)
        try:
            core.restore_adaptation(states)
        except ValueError as exc:
            raise CompanionError(
                f"adaptation state {path}: {exc}; start afresh with --reset-adaptation"
            ) from None
        if states:
            print(f"companion: adaptation continued from {path}", flush=True)
    return lambda: save_states(path, core.adaptation_states(), ids)


def _run_live(args: argparse.Namespace, relay: _StopRelay) -> int:
    import json
    from pathlib import Path

    from companion.app import LiveMonitor, LiveOptions, format_cycle, load_forecasters
    from companion.config import to_yaml
    from companion.decisions import AlertKind

    cfg = load_config_arg(args.live_config)
    if not args.live_test_forecaster:
        from models.threads import set_threads

        set_threads(args.live_threads)
    forecasters, names = load_forecasters(cfg, args.live_test_forecaster)
    opts = LiveOptions(
        conn=args.live_conn,
        action_enabled=not args.live_no_action,
        time_scale=args.live_time_scale,
        system_id=args.live_sysid or cfg.mavlink.autopilot_sysid,
        follow_new_autopilot=cfg.mavlink.follow_new_autopilot and args.live_sysid is None,
        max_wall_s=args.live_max_s,
        idle_exit_s=args.live_idle_s,
        record_tlog=args.live_record,
        record_mcap=args.live_mcap,
    )
    from companion.live_io import keep_previous

    for out in (args.live_record, args.live_mcap):
        if out and (kept := keep_previous(out)) is not None:
            print(f"companion: previous {out} kept as {kept}", flush=True)
    log = None
    if args.live_log:
        log_path = Path(args.live_log)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        if (kept := keep_previous(log_path)) is not None:
            old_cfg = log_path.with_suffix(".config.yaml")
            if old_cfg.exists():  # beside its log: cycles.1.jsonl, cycles.1.config.yaml
                old_cfg.rename(kept.with_suffix(".config.yaml"))
            print(f"companion: previous {log_path} kept as {kept}", flush=True)
        log_path.with_suffix(".config.yaml").write_text(to_yaml(cfg))
        log = open(log_path, "w")  # noqa: SIM115 - closed below
    quiet = args.live_quiet
    save_adaptation = None

    def on_cycle(result, t_ns):
        if not quiet or result.alerts or result.actions:
            print(format_cycle(result, t_ns), flush=True)
        if (
            save_adaptation is not None
            and not result.episode.active
            and any(a.kind is AlertKind.EPISODE for a in result.alerts)
        ):  # a taxi run ended this cycle (typed: the cycle's episode, not the alert's text)
            save_adaptation()  # after every taxi run: a crash loses at most the current one

    def on_event(t_ns, kind, detail):
        print(f"t={t_ns / 1e9:7.1f}s {kind.upper()}: {detail}", flush=True)

    mon = LiveMonitor(cfg, forecasters, opts, log, on_cycle, on_event)
    if args.live_log:
        save_adaptation = _persist_adaptation(mon.core, forecasters, Path(args.live_log), args)
    print(
        "companion: models "
        + ", ".join(f"{k}={v}" for k, v in names.items())
        + f"; action {cfg.action.profile.value}/{cfg.action.action.value}"
        + (" (disabled)" if args.live_no_action else ""),
        flush=True,
    )
    relay.attach(mon)
    try:
        summary = mon.run()
    finally:
        if log is not None:
            log.close()
        if save_adaptation is not None:
            save_adaptation()
    if args.live_summary:
        d = summary.to_json_dict()
        d["models"] = names
        Path(args.live_summary).write_text(json.dumps(d, indent=1))
    print(summary.line(), flush=True)
    return 0
