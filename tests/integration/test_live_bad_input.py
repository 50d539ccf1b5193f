"""Bad input on the live link: random bytes and truncated packets, lat = lon = 0 fixes, NaN
estimator outputs, a HEARTBEAT from another system. The monitor must not crash, must count each
kind, and must report it (a NOTICE STATUSTEXT the autopilot forwards, and the summary)."""

from __future__ import annotations

import os
import socket

import pytest
from _live_util import run_live, write_config

from mavlink_io.messages import Heartbeat
from mavlink_io.wire import Encoder

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]


def _inject(port: int, wait_for) -> None:
    """Another vehicle (system 42) and some garbage, sent straight to the monitor's port once
    the monitor has learnt the real autopilot; returns when the monitor has logged the other
    vehicle (it was heard, after the autopilot, and ignored)."""
    wait_for("AUTOPILOT: system 1 ")
    enc = Encoder(42, 1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _ in range(3):
            s.sendto(enc.encode(Heartbeat(10, 3, 129, 4, 4)), ("127.0.0.1", port))
            s.sendto(os.urandom(40), ("127.0.0.1", port))
            s.sendto(enc.encode(Heartbeat(10, 3, 129, 4, 4))[:7], ("127.0.0.1", port))
    wait_for("OTHER-VEHICLE: system 42 component 1 ignored")


def test_bad_input_is_counted_reported_and_survived(tmp_path):
    cfg = write_config(tmp_path / "m.yaml", "ardupilot-rover")
    faults = ("--garbage", "2", "--estimator-nan", "0.3", "--gps-dropout", "12:14")
    run = run_live(tmp_path, 89, 30.0, cfg, emulator_args=faults, inject=_inject)
    emu, mon = run.emulator, run.monitor
    assert run.monitor_rc == 0, run.monitor_out[-2000:]
    bad = mon["bad_input"]
    assert bad["bad_data"] > 0
    assert bad["no_fix_positions"] > 0
    assert bad["estimator_nan"] > 0
    assert bad["foreign_heartbeats"] >= 1
    assert mon["autopilot"] == [1, 1]  # the foreign heartbeat did not replace the autopilot
    assert mon["link"]["other_vehicles"] == 1 and mon["link"]["retargets"] == 0
    reports = [
        t for t in emu["statustexts"] if t["severity"] == 5 and t["text"].startswith("Link:")
    ]
    assert reports, emu["statustexts"]
    assert any("NaN est" in t["text"] for t in reports)
    assert "bad input:" in run.monitor_out and "bad_data" in run.monitor_out
    assert mon["cycles"] > 10  # it kept monitoring
    # NaN outputs are dropped by the core and raised as a health issue, not a crash
    assert "estimator_invalid" in mon["health_issues_seen"]
