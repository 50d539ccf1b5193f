"""Exceptions of the monitor room."""


class CompanionError(Exception):
    """Base of every error raised by companion/."""


class ConfigError(CompanionError):
    """A configuration value is missing or invalid; the message names key, value, expectation."""
