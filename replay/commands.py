"""Subcommands this room contributes to the `companion` CLI (see companion/cli.py)."""

import argparse


def add_commands(parser: argparse.ArgumentParser, sub: argparse._SubParsersAction) -> None:
    """Register this room's subcommands on ``sub`` (top-level options on ``parser``)."""
