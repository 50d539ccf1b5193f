"""Helpers for the emulator/MAVLink integration tests: free ports, a bounded emulator
subprocess that is always killed, and a minimal companion side built from mavlink_io."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from mavlink_io.connection import MavlinkLink
from mavlink_io.decode import Decoder
from mavlink_io.identity import HeartbeatSchedule

ROOT = Path(__file__).resolve().parents[2]


@contextlib.contextmanager
def emulator_thread(emulator, link: MavlinkLink) -> Iterator[None]:
    """Run an in-process ``sim.emulator.Emulator`` on a thread beside ``link`` (the companion
    side); on exit stop it, close both and check the thread ended."""
    import threading

    thread = threading.Thread(target=emulator.run, daemon=True)
    try:
        thread.start()
        yield
    finally:
        emulator.stop()
        thread.join(5)
        emulator.close()
        link.close()
    assert not thread.is_alive()


@contextlib.contextmanager
def emulator_process(*args: str, timeout_s: float = 60.0) -> Iterator[subprocess.Popen]:
    """`python -m sim.emulator ARGS` in its own process; SIGTERM then SIGKILL on exit."""
    env = dict(os.environ, MAVLINK20="1", OMP_NUM_THREADS="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim.emulator", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    proc.deadline = time.monotonic() + timeout_s  # type: ignore[attr-defined]
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)


def finish(proc: subprocess.Popen, timeout_s: float = 30.0) -> tuple[dict, str]:
    """Wait for the emulator to end (SIGTERM if it outlives ``timeout_s``); returns its summary
    (last stdout line, JSON) and the whole stdout."""
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err[-2000:]
    lines = [ln for ln in out.splitlines() if ln.strip()]
    return json.loads(lines[-1]), out


class Companion:
    """The companion half of a link: heartbeat, decoder, and every packet kept."""

    def __init__(self, port: int, component: int = 191) -> None:
        self.link = MavlinkLink(f"udpin:127.0.0.1:{port}", 1, component)
        self.decoder = Decoder()
        self.heartbeat = HeartbeatSchedule()
        self.samples: list = []
        self.packets: list = []

    def pump(self, seconds: float, until=None) -> bool:
        """Receive and decode for up to ``seconds``; stop early when ``until()`` is true.
        With ``until``, ``seconds`` is a bound (a first contact waits for the emulator's
        process to start, seconds on a loaded machine), not a timing goal."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            now = time.monotonic_ns()
            for hb in self.heartbeat.poll(now):
                self.link.send(hb)
            for pkt in self.link.recv(0.02):
                self.packets.append(pkt)
                self.samples.extend(self.decoder.decode(pkt, time.monotonic_ns()))
            if until is not None and until():
                return True
        return until is None

    def of(self, cls) -> list:
        return [s for s in self.samples if isinstance(s, cls)]

    def close(self) -> None:
        self.link.close()
