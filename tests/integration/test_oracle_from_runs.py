"""bench/oracle_bound.py --from-runs: a frontier recomputed from saved ticks (process pools)."""

from __future__ import annotations

import json

from bench.oracle_bound import action_onsets, load_runs, main


def test_a_frontier_recomputed_from_saved_runs_equals_the_one_computed_with_them(tmp_path, capsys):
    """Rule: --from-runs with the same rule reproduces the frontier of the run that saved the
    ticks (the enabled arms are deterministic in their seeds); under --rule free it acts on
    p_free and says so."""
    runs = tmp_path / "runs.json"
    args = ["--scenarios", "3", "--seed0", "13000", "--rollouts", "10", "--workers", "1"]
    args += ["--quiet", "--thresholds", "0.02,0.5"]
    assert main([*args, "--save-runs", str(runs)]) == 0
    first = json.loads(capsys.readouterr().out)
    assert main(["--from-runs", str(runs), "--thresholds", "0.02,0.5", "--workers", "1"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["frontier"] == first["frontier"] and again["seeds"] == [13000, 13002]
    assert again["rule"] == "wait" and again["from_runs"] == str(runs)
    assert main(["--from-runs", str(runs), "--rule", "free", "--workers", "1"]) == 0
    free = json.loads(capsys.readouterr().out)
    assert free["rule"] == "free"
    saved = load_runs(str(runs))
    nominal = [r for r in saved if r.nominal]
    for row in free["frontier"]:
        want = sum(action_onsets(r, row["p_star"], rule="free") for r in nominal)
        assert row["false_interventions"] == want
