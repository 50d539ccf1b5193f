"""Command-line options of the SITL-style autopilot emulator (`companion sim --conn ...`).

Kept apart from sim/emulator.py so that building the CLI parser imports no pymavlink.
"""

from __future__ import annotations

import argparse


def add_emulator_arguments(p: argparse.ArgumentParser) -> None:
    """Options that switch `companion sim` from an offline episode to a live MAVLink emulator."""
    p.add_argument(
        "--conn",
        help="run as a MAVLink autopilot emulator on this link, e.g. udpout:127.0.0.1:14550",
    )
    p.add_argument(
        "--profile",
        choices=("ardupilot-plane", "ardupilot-rover"),
        default="ardupilot-plane",
        help="which autopilot the emulator imitates (modes, heartbeat type)",
    )
    p.add_argument(
        "--speedup", type=float, default=1.0, help="simulated seconds per wall-clock second"
    )
    p.add_argument("--record", metavar="OUT.tlog", help="record everything sent and received")
    p.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing as ArduPilot with signing enabled: sign everything sent and "
        "accept only packets signed with this key (32 raw bytes or 64 hex digits); unsigned or "
        "wrongly signed packets are dropped and counted",
    )
    add_emulator_run_arguments(p)
    from sim.ads.emulation import add_ads_arguments

    add_ads_arguments(p)


def _interval(text: str) -> tuple[float, float]:
    """'START:END' in simulated seconds -> (start_s, end_s)."""
    try:
        a, b = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected START:END in simulated seconds, e.g. 20:25"
        ) from None
    if not 0 <= a < b:
        raise argparse.ArgumentTypeError(f"{text!r}: expected 0 <= START < END")
    return a, b


def _probability(text: str) -> float:
    try:
        p = float(text)
    except ValueError:
        p = -1.0
    if not 0.0 <= p <= 1.0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a probability in [0, 1]")
    return p


def _non_negative(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = -1.0
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number >= 0")
    return v


def add_emulator_run_arguments(p: argparse.ArgumentParser) -> None:
    """Run length, extra links, pilot model and fault injection of the live emulator."""
    p.add_argument(
        "--gcs",
        action="append",
        default=[],
        metavar="CONN",
        help="extra link (e.g. a ground station) that gets the telemetry and the companion's "
        "forwarded messages, as ArduPilot routes them; repeatable",
    )
    p.add_argument(
        "--duration", type=_non_negative, default=None, help="stop after this many simulated s"
    )
    p.add_argument(
        "--pilot-reaction",
        type=_non_negative,
        default=1.0,
        metavar="S",
        help="seconds before the simulated pilot steers after a switch to MANUAL",
    )
    p.add_argument(
        "--no-message-interval",
        action="store_true",
        help="answer SET_MESSAGE_INTERVAL with UNSUPPORTED (old firmware: REQUEST_DATA_STREAM only)",
    )
    p.add_argument(
        "--refuse-disarm-above",
        type=_non_negative,
        default=None,
        metavar="MPS",
        help="refuse an unforced disarm (FAILED) above this ground speed, as Plane does while "
        "it thinks it is flying (default: as measured in SITL, sim/stops.py: Plane 0.5 m/s, "
        "Rover never)",
    )
    f = p.add_argument_group("fault injection")
    f.add_argument(
        "--gps-dropout",
        type=_interval,
        action="append",
        default=[],
        metavar="START:END",
        help="no GPS fix in this simulated interval (lat = lon = 0, fix_type 1); repeatable",
    )
    f.add_argument(
        "--estimator-silence",
        type=_interval,
        action="append",
        default=[],
        metavar="START:END",
        help="no estimator outputs in this simulated interval; repeatable",
    )
    f.add_argument(
        "--packet-loss",
        type=_probability,
        default=0.0,
        help="drop each sent packet with this probability",
    )
    f.add_argument(
        "--garbage",
        type=_non_negative,
        default=0.0,
        metavar="HZ",
        help="random bytes or truncated packets written on the link, bursts per simulated s",
    )
    f.add_argument(
        "--link-loss",
        type=_interval,
        action="append",
        default=[],
        metavar="START:END",
        help="the link is dead in this simulated interval (nothing sent or received); repeatable",
    )
    f.add_argument(
        "--reboot-at",
        type=_non_negative,
        action="append",
        default=[],
        metavar="S",
        help="the autopilot reboots at this simulated time: 2 s silent, then time_boot_ms and "
        "sequence numbers restart and stream rates are back to the defaults; repeatable",
    )
    f.add_argument(
        "--estimator-nan",
        type=_probability,
        default=0.0,
        metavar="P",
        help="probability that an estimator output is NaN",
    )
