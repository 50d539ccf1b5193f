"""Exceptions of the forecasting-models room."""


class ModelError(Exception):
    """Base of every error raised by models/."""


class ArtifactError(ModelError):
    """A model file is corrupt, from another version, or does not match the live inputs."""


class DatasetError(ModelError):
    """A dataset file is missing, truncated, foreign or does not match the schema."""
