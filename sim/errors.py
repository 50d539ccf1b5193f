"""Exceptions of the simulator room."""


class SimError(Exception):
    """Base of every error raised by sim/."""
