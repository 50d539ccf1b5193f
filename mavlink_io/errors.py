"""Exceptions of the MAVLink I/O room."""


class MavlinkIOError(Exception):
    """Base of every error raised by mavlink_io/."""


class ConnectionStringError(MavlinkIOError):
    """A connection string the user typed cannot be understood."""
