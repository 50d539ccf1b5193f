"""deploy/companion.service, the systemd unit the README installs: restarted on failure, its
output in the journal, stopped with SIGTERM, and an ExecStart the companion command accepts."""

from __future__ import annotations

import configparser
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

UNIT = Path(__file__).resolve().parents[2] / "deploy" / "companion.service"


def _unit() -> configparser.ConfigParser:
    cp = configparser.ConfigParser(interpolation=None, strict=True)
    cp.optionxform = str  # systemd keys are case-sensitive
    cp.read_string(UNIT.read_text())
    return cp


def test_restarts_on_failure_logs_to_the_journal_and_stops_with_sigterm():
    s = _unit()["Service"]
    assert s["Restart"] == "on-failure" and float(s["RestartSec"]) > 0
    assert s["StandardOutput"] == "journal" and s["StandardError"] == "journal"
    assert s["KillSignal"] == "SIGTERM"  # the monitor's clean stop: logs flushed and closed
    assert "StartLimitBurst" in _unit()["Unit"]  # a start-up error does not loop for ever
    assert _unit()["Install"]["WantedBy"] == "multi-user.target"


def test_exec_start_is_a_live_monitor_command_line_the_cli_accepts():
    from cli.main import build_parser

    argv = shlex.split(_unit()["Service"]["ExecStart"])
    assert Path(argv[0]).name == "companion"
    args = build_parser().parse_args(argv[1:])
    assert args.live_conn and args.live_quiet and args.live_log and args.live_record


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze here")
def test_systemd_analyze_verifies_the_unit(tmp_path):
    exe = Path(sys.executable).with_name("companion")
    text = UNIT.read_text().replace("/opt/companion/.venv/bin/companion", str(exe))
    copy = tmp_path / "companion.service"
    copy.write_text(text)
    r = subprocess.run(
        ["systemd-analyze", "verify", str(copy)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
