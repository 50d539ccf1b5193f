"""Exceptions of the study runner (a part of the models room, so the CLI reports them)."""

from models.errors import ModelError


class StudyError(ModelError):
    """Base of every error raised by models/study/."""


class StudyConfigError(StudyError):
    """A study YAML file is missing, malformed or holds a value outside what is expected."""


class TrialError(StudyError):
    """A trial failed; carries the trial id so the user knows which one."""
