"""Live emulator session -> recordings -> replay: the replay makes the live run's decisions.

The emulator runs as a subprocess; the live monitor (``companion.app.LiveMonitor``, the code of
``companion --conn``) runs in this process with its tlog and MCAP recorders on. Both recorders
are stamped with the monitor's own driver clock, and that clock advances only when packets
arrive (see ``_EventClock``): then every input of the live core, its time included, is in the
log, which is what "the same inputs" has to mean for a bit-exact comparison. The live decision
log (JSONL cycle log) must equal the replayed cycles, line for line.
"""

from __future__ import annotations

import dataclasses
import io
import json
import socket
import subprocess
import sys
import time

import pytest

from companion.config import default_config
from companion.decisions import Requirement
from companion.testing_forecaster import trend_forecasters
from replay.driver import replay_file

pytestmark = pytest.mark.integration

SEED = 53  # the demo's scenario: the estimator locks on a wrong line, cte violation ~44 s
SPEEDUP = 10
DURATION_S = 60.0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _EventClock:
    """A wall clock (ns, whole microseconds) that moves only on a receive that got packets,
    and starts with the first packet (the emulator's start-up is not part of the session).

    Idle loop iterations then poll the core at the time of the last packets, so no live poll
    happens at a time the log does not hold. Everything else is the real live loop."""

    def __init__(self) -> None:
        self.now = time.monotonic_ns() // 1000 * 1000
        self.offset = 0
        self.got_any = False

    def __call__(self) -> int:
        return self.now

    def advance(self) -> int:
        """The time to stamp the next receive with."""
        mono = time.monotonic_ns() // 1000 * 1000
        if not self.got_any:
            self.offset = mono - self.now  # hold time still until the first packet
        return max(mono - self.offset, self.now + 1000) if self.got_any else self.now


def _config():
    cfg = default_config()
    # A loaded CI machine must not turn into a forecast-deadline health issue in one run only.
    return dataclasses.replace(
        cfg, health=dataclasses.replace(cfg.health, forecaster_deadline_ms=60_000.0)
    )


def _forecasters():
    return {Requirement(k): v for k, v in trend_forecasters().items()}


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    import mavlink_io.connection as conn_mod
    import mavlink_io.tlog as tlog_mod
    from companion.app import LiveMonitor, LiveOptions

    d = tmp_path_factory.mktemp("live")
    port = _free_udp_port()
    clock = _EventClock()
    proc: list[subprocess.Popen] = []
    cmd = [sys.executable, "-m", "sim.emulator", "--conn", f"udpout:127.0.0.1:{port}",
           "--seed", str(SEED), "--speedup", str(SPEEDUP), "--duration", str(DURATION_S)]  # fmt: skip

    def on_event(t_ns, kind, detail):
        if kind == "start" and not proc:
            proc.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))

    log = io.StringIO()
    opts = LiveOptions(
        conn=f"udpin:127.0.0.1:{port}",
        time_scale=SPEEDUP,
        record_tlog=str(d / "live.tlog"),
        record_mcap=str(d / "live.mcap"),
    )
    mon = LiveMonitor(_config(), _forecasters(), opts, log, on_event=on_event, wall_ns=clock)
    orig_recv = conn_mod.MavlinkLink.recv
    orig_tlog = tlog_mod.TlogWriter
    idle = [0]

    def recv(self, timeout_s=0.0, max_packets=256):
        # Stamp what this call receives (the recorders run inside recv) with the new time;
        # keep the old one if nothing came.
        before = clock.now
        clock.now = clock.advance()
        pkts = orig_recv(self, timeout_s, max_packets)
        if pkts:
            clock.got_any = True
            idle[0] = 0
        else:
            clock.now = before
            idle[0] += 1
            if proc and proc[0].poll() is not None and idle[0] > 50:
                mon.stop("emulator finished")
            if time.monotonic() - t_start > 120:
                mon.stop("test timeout")
        return pkts

    class DriverClockTlog(orig_tlog):
        def __init__(self, path, clock_us=None):
            super().__init__(path, clock_us=lambda: mon.now_ns() // 1000)

    t_start = time.monotonic()
    conn_mod.MavlinkLink.recv = recv
    tlog_mod.TlogWriter = DriverClockTlog
    try:
        summary = mon.run()
    finally:
        conn_mod.MavlinkLink.recv = orig_recv
        tlog_mod.TlogWriter = orig_tlog
        for p in proc:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    assert proc and proc[0].returncode == 0, proc[0].stderr.read().decode()[-2000:]
    live = [json.loads(line) for line in log.getvalue().splitlines() if line.strip()]
    for c in live:
        for f in c["forecasts"].values():
            f.pop("latency_ms", None)
    return d, summary, live


def _replayed(path):
    run = replay_file(path, _config(), _forecasters())
    return run, [c.to_json_dict(include_timing=False) for c in run.cycles]


def test_live_session_warned_and_acted(session):
    _, summary, live = session
    assert summary.warnings >= 1, "the scenario should make the live monitor warn"
    assert any(c["forecasts"] for c in live)


def test_tlog_replay_makes_the_live_decisions(session):
    d, _, live = session
    run, replayed = _replayed(d / "live.tlog")
    assert run.stats.bad_packets == 0
    # After the last packet the live loop may poll on (the link went quiet): not in the log.
    live = [c for c in live if c["t_ns"] <= run.last_t_ns]
    assert len(replayed) == len(live)
    for k, (a, b) in enumerate(zip(live, replayed, strict=True)):
        assert a == b, f"cycle {k} at t={a['t_ns']} differs"


def test_mcap_of_the_session_makes_the_live_decisions(session, tmp_path):
    from replay.mcap_out import tlog_packets, write_raw_mcap

    d, _, live = session
    mc = tmp_path / "session.mcap"
    write_raw_mcap(mc, ((t, b) for t, b, _ in tlog_packets(d / "live.tlog")))
    run, replayed = _replayed(mc)
    assert run.stats.kind == "mcap" and run.stats.bad_packets == 0
    live = [c for c in live if c["t_ns"] <= run.last_t_ns]
    assert replayed == live


def test_live_mcap_recording_holds_the_packets_of_the_tlog(session):
    from replay.sources import make_source

    d, _, _ = session

    # The live MCAP recorder stamps Unix wall-clock time, the tlog (here) the driver clock:
    # same packets, same order, other times.
    def untimed(path):
        src = make_source(path)
        return [dataclasses.replace(s, t_ns=0) for s in src.samples()], src.stats()

    a, sa = untimed(d / "live.tlog")
    b, sb = untimed(d / "live.mcap")
    assert sb.kind == "mcap" and sb.bad_packets == 0
    assert a == b
