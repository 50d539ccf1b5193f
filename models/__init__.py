"""Forecasting models: the four forecasters, windowing, training, artifacts and metrics.

Importing ``models`` is cheap (no torch); the heavy modules load on first use:

- ``models.load(path)`` -> Forecaster (``path`` or ``"default:cte"`` / ``"default:he"``)
- ``models.load_default(target)`` -> the shipped TFT for ``"cte"`` or ``"he"``
- ``models.train.train(config, dataset)``, ``models.evaluate.evaluate(forecaster, dataset)``,
  ``models.artifact.save(forecaster, path)``
"""

from __future__ import annotations

__all__ = ["load", "load_default", "save"]


def load(path, **kwargs):
    """Load a model artifact (see ``models.artifact.load``)."""
    from models.artifact import load as _load

    return _load(path, **kwargs)


def load_default(target: str, **kwargs):
    """The shipped default TFT for ``target`` ("cte" or "he")."""
    from models.artifact import load_default as _load_default

    return _load_default(target, **kwargs)


def save(forecaster, path, **kwargs):
    """Write a forecaster artifact (see ``models.artifact.save``)."""
    from models.artifact import save as _save

    return _save(forecaster, path, **kwargs)
