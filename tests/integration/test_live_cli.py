"""The live monitor's command line: help without --conn, one-line errors, clean SIGTERM."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
from _live_util import ENV, free_udp_port

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]


def _companion(*args: str, timeout: float = 30) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=ENV,
    )


def test_no_subcommand_and_no_conn_prints_help_and_exits_2():
    r = _companion()
    assert r.returncode == 2
    assert "--conn" in r.stderr and "demo" in r.stderr


def test_bad_connection_string_is_one_line_and_status_2():
    r = _companion("--conn", "bogus:1", "--test-forecaster")
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "bogus:1" in r.stderr
    assert "Traceback" not in r.stderr


def test_missing_config_file_is_one_line_and_status_2(tmp_path):
    r = _companion("--conn", "udp:14550", "--config", str(tmp_path / "nope.yaml"))
    assert r.returncode == 2 and "nope.yaml" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_ends_the_monitor_cleanly_with_a_summary_line(tmp_path, sig):
    port = free_udp_port()
    log = tmp_path / "c.jsonl"
    p = subprocess.Popen(
        [sys.executable, "-m", "cli", "--conn", f"udpin:127.0.0.1:{port}"]
        + ["--test-forecaster", "--log", str(log), "--max-seconds", "30"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        end = time.monotonic() + 20
        line = ""
        while "START: listening" not in line and time.monotonic() < end:
            line = p.stdout.readline()
        p.send_signal(sig)
        out, err = p.communicate(timeout=15)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, err
    last = out.strip().splitlines()[-1]
    assert last.startswith("companion: ") and f"stopped by {sig.name}" in last, out
    assert "autopilot never heard" in last
    assert log.with_suffix(".config.yaml").exists()  # the effective config beside the log


def test_adaptation_state_is_kept_beside_the_log_and_continued_after_a_restart(tmp_path):
    """Rule: the decision thresholds' adaptation survives a restart (OUT.adaptation.json
    beside the log). (Refusals and --reset-adaptation: tests/unit/test_adaptation.py.)"""
    import json

    log = tmp_path / "c.jsonl"
    base = ("--conn", f"udpin:127.0.0.1:{free_udp_port()}", "--test-forecaster", "--log", str(log))
    r = _companion(*base, "--max-seconds", "1")
    assert r.returncode == 0, r.stderr
    state = log.with_suffix(".adaptation.json")
    body = json.loads(state.read_text())
    assert body["format"] == "companion-adaptation" and set(body["requirements"]) == {"cte", "he"}
    r = _companion(*base, "--max-seconds", "1")
    assert r.returncode == 0 and "adaptation continued" in r.stdout
