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
