"""Exceptions of the study room (cli/main.py reports them as one line, status 2)."""


class StudyError(Exception):
    """Base of every error raised by study/."""


class StudyConfigError(StudyError):
    """A study YAML file is missing, malformed or holds a value outside what is expected."""


class TrialError(StudyError):
    """A trial failed; carries the trial id so the user knows which one."""
