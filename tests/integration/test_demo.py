"""`companion demo`: emulator process + monitor on loopback, summary JSON judged from ground
truth. Most tests use the analytic test forecaster so they do not depend on trained artifacts;
one runs the quick start itself (`make demo`: shipped TFTs, built-in configuration)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from _live_util import ENV, write_config

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]

KEYS = {
    "scenario_seed",
    "warnings",
    "first_warning_s",
    "first_violation_s",
    "lead_time_s",
    "action",
    "action_acked",
    "prevented",
}


def _demo(tmp_path, *extra: str, shipped: bool = False) -> dict:
    plot = tmp_path / "demo.png"
    if shipped:  # exactly the quick start's defaults, plus --json and a plot path
        args = ["--plot", str(plot)]
    else:
        # CTE only: the analytic test model's heading forecasts are too jumpy to stay silent.
        # Seed 70: the analytic model warns early enough for ArduRover's coast (sim/stops.py);
        # on the default seed its 2 s warning is too late for a 0.7 m coast.
        cfg = write_config(tmp_path / "m.yaml", "ardupilot-rover", he=False)
        args = ["--test-forecaster", "--config", str(cfg), "--speedup", "8", "--seed", "70"]
        args += ["--profile", "ardupilot-rover", "--plot", str(plot)]
    r = subprocess.run(
        [sys.executable, "-m", "cli", "demo", "--json", *args, *extra],
        capture_output=True,
        text=True,
        timeout=140,
        env=ENV,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    out = [ln for ln in r.stdout.splitlines() if ln.strip()]
    assert len(out) == 1, r.stdout[-2000:]  # --json: exactly one JSON object on stdout
    d = json.loads(out[0])
    assert set(d) >= KEYS
    assert plot.stat().st_size > 10_000 and d["plot"] == str(plot)
    return d


def test_demo_action_prevents_the_violation_the_counterfactual_has(tmp_path):
    d = _demo(tmp_path)
    assert d["scenario_seed"] == 70 and d["violated_requirement"] == "CTE"
    assert d["counterfactual_violation_s"] is not None
    assert d["warnings"] >= 1 and d["first_warning_s"] is not None
    assert d["first_violation_s"] is None  # ground truth: the emulator's true cte stayed < 5 m
    assert d["lead_time_s"] >= 1.0 and d["lead_time_basis"] == "counterfactual"
    assert d["action"] == "hold" and d["action_acked"] is True
    assert d["prevented"] is True and d["max_abs_cte_m"] < 5.0


def test_demo_no_action_warns_but_the_violation_happens(tmp_path):
    d = _demo(tmp_path, "--no-action")
    assert d["action_enabled"] is False and d["action"] is None and d["action_acked"] is None
    assert d["prevented"] is False
    assert d["first_violation_s"] is not None
    assert abs(d["first_violation_s"] - d["counterfactual_violation_s"]) < 0.2
    assert d["lead_time_s"] >= 1.0 and d["lead_time_basis"] == "actual"
    assert d["mode_changes"] == []


def test_quick_start_demo_with_the_shipped_models_warns_early_and_prevents_the_violation(
    tmp_path,
):
    d = _demo(tmp_path, shipped=True)
    assert d["scenario_seed"] == 53 and d["violated_requirement"] == "CTE"
    assert d["first_violation_s"] is None and d["prevented"] is True
    assert d["lead_time_s"] >= 1.0
    assert d["action"] == "hold" and d["action_acked"] is True
