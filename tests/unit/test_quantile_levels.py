"""A decision quantile must be one of the levels the models forecast. Before: ``policy.quantile:
0.99`` and ``replay --quantile 0.99`` were accepted, then every requirement was disabled (no
forecast at that level) and a violating log replayed to 0 warnings, recall 0.0, no error."""

from __future__ import annotations

import dataclasses

import pytest

from companion.config import default_config, quantile_level
from companion.errors import ConfigError
from models.api import QUANTILES


def test_replay_quantile_off_the_model_levels_is_one_line_and_status_2(tmp_path, capsys):
    from cli.main import main

    log = tmp_path / "never_read.tlog"
    log.write_bytes(b"")
    assert main(["replay", str(log), "--quantile", "0.99", "--report", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "--quantile" in err[0] and "0.99" in err[0] and str(list(QUANTILES)) in err[0]


def test_replay_refuses_a_model_without_the_configured_level(monkeypatch):
    """Rule: the levels named are the model's own when its artifact offers others."""
    from companion.testing_forecaster import TrendForecaster
    from replay.run import load_forecasters

    class _FewLevels(TrendForecaster):
        def __init__(self):
            super().__init__("cte")
            self.spec = dataclasses.replace(self.spec, quantiles=(0.05, 0.5, 0.95))

    import replay.run as run

    monkeypatch.setattr(run, "load_model", lambda spec: _FewLevels())
    cfg = dataclasses.replace(
        default_config(), he=dataclasses.replace(default_config().he, enabled=False)
    )
    with pytest.raises(
        ConfigError, match=r"cte decision quantile .*\[0\.05, 0\.5, 0\.95\], found 0\.975"
    ):
        load_forecasters(cfg, None)


def test_every_model_level_is_accepted_as_itself():
    for level in QUANTILES:
        assert quantile_level(level + 1e-12, "policy.quantile") == level
