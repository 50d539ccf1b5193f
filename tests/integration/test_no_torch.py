"""The monitor never imports torch: `companion --conn` beside the emulator, `companion replay` and
`companion demo`, each a subprocess in which importing torch is impossible (a sitecustomize
meta-path hook that refuses it and records the attempt), with the shipped models (NumPy).

Rule: a companion computer without torch installed runs the monitor (torch is the training
extra, pyproject.toml). An attempt that some code caught and survived still fails the test.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _live_util import ENV, free_udp_port, write_config

pytestmark = pytest.mark.integration

BLOCKER = """
import atexit, os, sys
_LOG = os.environ["NO_TORCH_LOG"]

class _NoTorch:
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            with open(_LOG, "a") as f:
                f.write(name + "\\n")
            raise ImportError(f"torch is not installed here ({name})")
        return None

sys.meta_path.insert(0, _NoTorch())

@atexit.register
def _report():
    if "torch" in sys.modules:
        with open(_LOG, "a") as f:
            f.write("torch in sys.modules\\n")
"""


def _env(tmp: Path) -> tuple[dict, Path]:
    site = tmp / "no_torch_site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(BLOCKER)
    log = tmp / "torch_imports.txt"
    log.write_text("")
    return {**ENV, "PYTHONPATH": str(site), "NO_TORCH_LOG": str(log)}, log


def test_the_blocker_really_blocks_torch(tmp_path):
    env, log = _env(tmp_path)
    out = subprocess.run(
        [sys.executable, "-c", "import torch"], env=env, capture_output=True, text=True, timeout=60
    )
    assert out.returncode != 0 and "torch is not installed here" in out.stderr
    assert log.read_text() == "torch\n"


def test_replay_runs_the_shipped_models_without_torch(tmp_path):
    from replay.synth import VIOLATING, synth_packets, write_tlog

    scenario, seed, index = VIOLATING
    tlog = tmp_path / "run.tlog"
    write_tlog(tlog, list(synth_packets(scenario, seed, index, max_s=25.0)))
    env, log = _env(tmp_path)
    out = subprocess.run(
        [sys.executable, "-m", "cli", "replay", str(tlog), "--report", str(tmp_path / "out")],
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert log.read_text() == ""
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["forecast_cycles"] > 0


def test_demo_runs_without_torch(tmp_path):
    env, log = _env(tmp_path)
    cmd = [sys.executable, "-m", "cli", "demo", "--json", "--speedup", "10", "--duration", "20"]
    cmd += ["--plot", str(tmp_path / "demo.png")]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=180, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    assert log.read_text() == ""
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["cycles"] > 0 and "tft" in result["models"]["cte"]


def test_live_monitor_beside_the_emulator_runs_without_torch(tmp_path):
    env, log = _env(tmp_path)
    port, speedup = free_udp_port(), 6.0
    summary = tmp_path / "summary.json"
    mon_cmd = [sys.executable, "-m", "cli", "--conn", f"udpin:127.0.0.1:{port}"]
    mon_cmd += ["--config", str(write_config(tmp_path / "monitor.yaml"))]
    mon_cmd += ["--time-scale", str(speedup), "--idle-exit", "1.5", "--max-seconds", "60"]
    mon_cmd += ["--summary-json", str(summary), "--quiet"]
    emu_cmd = [sys.executable, "-m", "cli", "sim", "--conn", f"udpout:127.0.0.1:{port}"]
    emu_cmd += ["--seed", "7", "--speedup", str(speedup), "--duration", "24"]
    mon = subprocess.Popen(
        mon_cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    emu = None
    try:
        lines = []
        end = time.monotonic() + 60
        while time.monotonic() < end:  # the port is bound before the emulator talks
            line = mon.stdout.readline()
            lines.append(line)
            if "START: listening" in line or not line:
                break
        assert "START: listening" in lines[-1], "".join(lines)
        emu = subprocess.Popen(
            emu_cmd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        emu.wait(timeout=60)
        rest, _ = mon.communicate(timeout=60)
    finally:
        for p in (emu, mon):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    assert mon.returncode == 0, "".join(lines) + rest
    assert log.read_text() == ""
    s = json.loads(summary.read_text())
    assert s["cycles"] > 0 and "tft" in s["models"]["cte"], s
