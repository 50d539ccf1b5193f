"""Live emulator session -> recordings -> replay: the replay makes the live run's decisions.

The emulator runs as a subprocess; the live monitor (``companion.app.LiveMonitor``, the code of
``companion --conn``) runs in this process with its tlog and MCAP recorders on. The recorders
stamp each packet with the Unix time at start plus the driver time its samples got. Here the
driver's wall clock advances only when packets arrive (see ``_EventClock``), so the live loop
never polls the core at a time the log does not hold: then every input of the live core, its
time included, is in the log. The live decision log (JSONL cycle log) must equal the replayed
cycles line for line, every field, once the recorders' constant start offset is taken off.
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

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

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
    idle = [0]

    def recv(self, timeout_s=0.0, max_packets=256):
        # The live loop reads its clock after this returns: a new time only if packets came.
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

    t_start = time.monotonic()
    conn_mod.MavlinkLink.recv = recv
    try:
        summary = mon.run()
    finally:
        conn_mod.MavlinkLink.recv = orig_recv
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


def _shift(c: dict, dt: int) -> dict:
    """A cycle dict with every absolute time moved by ``dt`` ns."""
    c = json.loads(json.dumps(c))
    c["t_ns"] -= dt
    if c["estimator_t_ns"] is not None:
        c["estimator_t_ns"] -= dt
    for a in c["alerts"] + c["actions"]:
        a["t_ns"] -= dt
    if c["episode"]["start_t_ns"] is not None:
        c["episode"]["start_t_ns"] -= dt
    return c


def _same_as_live(replayed: list[dict], live: list[dict], last_t_ns: int) -> None:
    offset = replayed[0]["t_ns"] - live[0]["t_ns"]  # the recorders' Unix time at start
    assert offset % 1000 == 0
    # After the last packet the live loop may poll on (the link went quiet): not in the log.
    live = [c for c in live if c["t_ns"] + offset <= last_t_ns]
    assert len(replayed) == len(live)
    for k, (a, b) in enumerate(zip(live, replayed, strict=True)):
        assert a == _shift(b, offset), f"cycle {k} at t={a['t_ns']} differs"


def test_live_session_warned_and_acted(session):
    _, summary, live = session
    # A breach alert of either severity: on a loaded machine the first one can already be the
    # CRITICAL (the breach predicted within 1 s), with no WARNING before it.
    assert summary.warnings + summary.criticals >= 1, "the scenario should make the monitor warn"
    assert any(c["forecasts"] for c in live)


def test_tlog_replay_makes_the_live_decisions(session):
    d, _, live = session
    run, replayed = _replayed(d / "live.tlog")
    assert run.stats.bad_packets == 0
    _same_as_live(replayed, live, run.last_t_ns)


def test_mcap_replay_makes_the_live_decisions(session):
    d, _, live = session
    run, replayed = _replayed(d / "live.mcap")
    assert run.stats.kind == "mcap" and run.stats.bad_packets == 0
    _same_as_live(replayed, live, run.last_t_ns)


def test_live_mcap_and_tlog_hold_the_same_samples(session):
    from replay.sources import make_source

    d, _, _ = session
    a, b = (list(make_source(d / f"live.{x}").samples()) for x in ("tlog", "mcap"))
    assert a and a == b
