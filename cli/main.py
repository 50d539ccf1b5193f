"""The `companion` command line: one parser, subcommands contributed by each room.

Each room exposes ``add_commands(subparsers)`` in its ``commands`` module; handlers receive the
parsed namespace and return an exit status. Heavy imports (torch, pymavlink) happen inside the
handlers so `companion --help` stays fast. Only this module exits the process: library code
raises its room's exception, and a user mistake becomes one line on stderr and status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# Explicit registry (no discovery): the rooms that contribute subcommands.
# sim.commands before replay.commands: replay adds `from-logs` to sim's `dataset` group.
COMMAND_MODULES = (
    "sim.commands",
    "models.commands",
    "study.commands",
    "companion.commands",
    "harness.commands",
    "replay.commands",
)


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors as one line and exit status 2."""

    def error(self, message: str) -> None:  # pragma: no cover - exercised via CLI tests
        sys.stderr.write(f"companion: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="companion",
        description="Onboard safety monitor for learning-enabled taxiing aircraft.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_commands(parser, sub)
    return parser


def _user_errors() -> tuple[type[BaseException], ...]:
    from companion.errors import CompanionError
    from mavlink_io.errors import MavlinkIOError
    from models.errors import ModelError
    from replay.errors import ReplayError
    from sim.errors import SimError
    from study.errors import StudyError

    return (CompanionError, MavlinkIOError, ModelError, ReplayError, SimError, StudyError)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = getattr(args, "func", None)
    if handler is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(handler(args) or 0)
    except _user_errors() as exc:
        sys.stderr.write(f"companion: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("companion: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
