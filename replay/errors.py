"""Exceptions of the replay room."""


class ReplayError(Exception):
    """Base of every error raised by replay/."""


class LogFormatError(ReplayError):
    """A log file is empty, foreign or unreadable as a whole."""
