"""`companion demo --case ads`: the lane-keeping car in heavy fog, the emulator in its own
process and the live monitor with the shipped ADS model over UDP loopback; judged from the
emulator's ground truth and the offline counterfactual."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from _live_util import ENV

pytestmark = [pytest.mark.integration, pytest.mark.timeout(170)]


def test_ads_demo_warns_and_hold_keeps_the_car_on_the_road(tmp_path):
    plot = tmp_path / "demo.png"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "cli",
            "demo",
            "--case",
            "ads",
            "--json",
            "--speedup",
            "6",
            "--plot",
            str(plot),
        ],  # fmt: skip
        capture_output=True,
        text=True,
        timeout=160,
        env=ENV,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    d = json.loads([ln for ln in r.stdout.splitlines() if ln.strip()][-1])
    assert d["models"] == {"cte": "default:ads"} or "ads" in d["models"]["cte"]
    assert d["counterfactual_departure_s"] is not None  # without action the car leaves the road
    assert d["warnings"] >= 1 and d["first_warning_s"] is not None
    assert d["first_warning_s"] < d["counterfactual_departure_s"]
    assert d["action"] == "hold" and d["action_acked"] is True
    assert d["departure_prevented"] is True and d["stopped_s"] is not None
    assert plot.stat().st_size > 10_000
