"""bench.replay measures the shipped models or says it cannot: a model that fails to load is
one line on stderr and status 2. Before: it quietly replayed with the analytic test
forecaster and reported those numbers as the replay speed."""

from __future__ import annotations

from replay.run import load_model as _load_model


def _broken(spec):
    """The shipped models fail to load; anything else loads as usual."""
    from models.errors import ArtifactError

    if spec.startswith("default:"):
        raise ArtifactError(f"{spec}: cannot read the artifact (truncated)")
    return _load_model(spec)


def test_a_shipped_model_that_fails_to_load_is_an_error_not_a_fallback(monkeypatch, capsys):
    import replay.run
    from bench import replay as bench_replay

    monkeypatch.setattr(replay.run, "load_model", _broken)
    assert bench_replay.main(["--json", "--repeat", "1"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.strip().splitlines() == [
        "bench.replay: error: default:cte: cannot read the artifact (truncated)"
    ]


def test_the_analytic_forecaster_runs_only_when_asked_and_is_named():
    from bench.replay import _forecasters

    fc, sources = _forecasters(None, test_forecaster=True)
    assert set(sources.values()) == {"analytic trend (--test-forecaster, plumbing only)"}
    assert all(type(f).__name__ == "TrendForecaster" for f in fc.values())


def test_a_run_prints_its_json(capsys):
    # Rule: a benchmark that is not run is a defect; the success path once crashed on a name
    # (sys) bound only inside the error branch, after the replay had finished.
    import json

    from bench import replay as bench_replay

    assert bench_replay.main(["--json", "--repeat", "1", "--duration", "20"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["imports_torch"] in (True, False)
