"""Exceptions of the simulator room."""


class SimError(Exception):
    """Base of every error raised by sim/."""


class DatasetError(SimError):
    """A dataset file is missing, truncated, foreign or does not match the schema."""
