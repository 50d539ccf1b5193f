"""Helpers of the live-monitor integration tests: two real processes (the emulator and the
monitor) on a free UDP port of 127.0.0.1, bounded in time and always killed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from mavlink_io.connection import free_udp_port

ENV = {**os.environ, "MAVLINK20": "1", "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
SPEEDUP = 6.0


def write_config(path: Path, profile: str = "ardupilot-rover", he: bool = True) -> Path:
    """A monitor.yaml for the tests: the emulator's profile, staleness timeouts that tolerate
    the jitter of a sped-up clock (2.5 simulated s against a 1 Hz estimator)."""
    action = "hold" if profile == "ardupilot-rover" else "manual"
    path.write_text(
        f"""version: 1
requirements:
  he: {{enabled: {str(he).lower()}}}
action: {{profile: {profile}, action: {action}}}
health: {{telemetry_timeout_s: 2.5, estimator_timeout_s: 2.5}}
"""
    )
    return path


@dataclass
class LiveRun:
    emulator: dict  # the emulator's final JSON summary (ground truth)
    monitor: dict  # the monitor's --summary-json
    monitor_out: str
    monitor_rc: int
    cycle_log: list[dict]


def _stop(p: subprocess.Popen, timeout: float) -> None:
    if p.poll() is None:
        p.terminate()
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def run_live(
    tmp: Path,
    seed: int,
    duration_s: float,
    config: Path,
    profile: str = "ardupilot-rover",
    emulator_args: tuple[str, ...] = (),
    monitor_args: tuple[str, ...] = (),
    speedup: float = SPEEDUP,
    inject=None,
) -> LiveRun:
    """Monitor (`companion --conn udpin`) and emulator (`companion sim --conn udpout`) as two
    processes; ``inject(port, wait_for)`` runs in this process while they do (extra traffic;
    ``wait_for(text)`` blocks until the monitor printed a line containing ``text``)."""
    port = free_udp_port()
    summary, log = tmp / "summary.json", tmp / "cycles.jsonl"
    mon_cmd = [sys.executable, "-m", "cli", "--conn", f"udpin:127.0.0.1:{port}"]
    mon_cmd += ["--config", str(config), "--test-forecaster", "--time-scale", str(speedup)]
    mon_cmd += ["--idle-exit", "1.5", "--max-seconds", str(duration_s / speedup + 40)]
    mon_cmd += ["--summary-json", str(summary), "--log", str(log), "--quiet", *monitor_args]
    emu_cmd = [sys.executable, "-m", "cli", "sim", "--conn", f"udpout:127.0.0.1:{port}"]
    emu_cmd += ["--seed", str(seed), "--speedup", str(speedup), "--profile", profile]
    emu_cmd += ["--duration", str(duration_s), *emulator_args]
    mon = subprocess.Popen(
        mon_cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV
    )
    mon_lines: list[str] = []
    reader = threading.Thread(target=lambda: mon_lines.extend(mon.stdout), daemon=True)
    reader.start()
    emu = None

    def wait_for(text: str, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        while not any(text in ln for ln in list(mon_lines)):
            assert time.monotonic() < end, f"monitor never printed {text!r}: {mon_lines[-20:]}"
            time.sleep(0.05)

    try:
        wait_for("START: listening")  # the port is bound before the emulator starts talking
        emu = subprocess.Popen(
            emu_cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV
        )
        if inject is not None:
            inject(port, wait_for)
        emu_out, _ = emu.communicate(timeout=duration_s / speedup + 40)
        mon.wait(timeout=20)
        reader.join(timeout=5)
    finally:
        for p in (emu, mon):
            if p is not None:
                _stop(p, 5)
    mon_out = "".join(mon_lines)
    lines = [ln for ln in emu_out.splitlines() if ln.startswith("{")]
    assert lines, f"emulator gave no summary:\n{emu_out[-2000:]}"
    assert summary.exists(), f"monitor wrote no summary (rc {mon.returncode}):\n{mon_out[-3000:]}"
    cycles = [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
    return LiveRun(
        json.loads(lines[-1]), json.loads(summary.read_text()), mon_out, mon.returncode, cycles
    )


def breach_texts(emulator: dict, label: str | None = None) -> list[dict]:
    """STATUSTEXTs the emulator received that announce a predicted breach (WARNING or worse)."""
    return [
        t
        for t in emulator["statustexts"]
        if t["severity"] <= 4
        and ("breach" in t["text"] or "CRIT" in t["text"])
        and (label is None or t["text"].startswith(label + " "))
    ]
