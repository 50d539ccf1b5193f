"""Link faults on real transports: a serial adapter unplugged and plugged back (a pty pair), a
TCP peer gone and back (a local TCP server, and the monitor as the server), the autopilot's UDP
source port changing, and the monitor killed with SIGKILL mid-run and restarted.

The live loop runs in this process (``LiveMonitor.start``/``step``) against a scripted
autopilot writing hand-made packets; steps synchronise on what the monitor reports (events),
with a bound on the number of steps so a broken monitor fails instead of hanging."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from companion.app import LiveMonitor, LiveOptions, load_forecasters
from mavlink_io import messages as m
from mavlink_io.wire import Encoder, PacketParser

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

_AP = Encoder(1, 1)


def _ap_bytes(k: int) -> bytes:
    """One 100 ms of a scripted autopilot at rest: heartbeat (every 10th), position, attitude."""
    out = b""
    if k % 10 == 0:
        out += _AP.encode(m.Heartbeat(10, 3, 129, 10, 4))
    lat, lon = 471968900 + k, -1193326000
    out += _AP.encode(m.GlobalPositionInt(1000 + 100 * k, lat, lon, 360000, 0, 0, 0, 0, 5370))
    out += _AP.encode(m.AttitudeMsg(1000 + 100 * k, 0.0, 0.0, 0.937))
    return out


class _Monitor:
    """A LiveMonitor (test forecaster) on ``conn``, stepped by hand, events kept."""

    def __init__(self, conn: str) -> None:
        from companion.config import default_config

        cfg = default_config()
        fc, _ = load_forecasters(cfg, test_forecaster=True)
        self.events: list[tuple[str, str]] = []
        opts = LiveOptions(conn=conn, reopen_s=0.2)
        self.mon = LiveMonitor(cfg, fc, opts, on_event=lambda t, k, d: self.events.append((k, d)))
        self.mon.start()

    def step_until(self, cond, feed=None, steps: int = 3000) -> None:
        """Step (each waits up to 10 ms for packets) until ``cond()``; ``feed(k)`` runs first
        at each step (the autopilot's side)."""
        for k in range(steps):
            if feed is not None:
                feed(k)
            self.mon.step()
            if cond():
                return
        raise AssertionError(f"condition never held; events: {self.events[-10:]}")

    def has(self, kind: str, text: str = "") -> bool:
        return any(k == kind and text in d for k, d in self.events)

    def count(self, kind: str, text: str = "") -> int:
        return sum(1 for k, d in self.events if k == kind and text in d)

    def close(self):
        self.mon.stop("test")
        try:
            return self.mon.summary()
        finally:
            self.mon.close()


def test_serial_adapter_unplugged_and_plugged_back_is_reported_and_reopened(tmp_path):
    """Rule: a serial link whose device goes away mid-run (reads fail: EIO) does not end the
    monitor: it reports once, retries, and when the device is back (same path) it reopens it
    and hears the autopilot again."""
    dev = tmp_path / "ttyAP"  # a stable name, as udev gives /dev/serial/by-id/...

    def plug():
        master, slave = os.openpty()
        if dev.is_symlink():
            dev.unlink()
        dev.symlink_to(os.ttyname(slave))
        os.close(slave)
        return master

    master = [plug()]
    mon = _Monitor(f"serial:{dev}:115200")
    try:
        mon.step_until(lambda: mon.has("autopilot"), lambda k: os.write(master[0], _ap_bytes(k)))
        os.close(master[0])  # unplugged: the pty's slave side now fails every read
        mon.step_until(lambda: mon.has("link-error", "reopen failed"))
        assert mon.count("link-error", "failed:") >= 1
        master[0] = plug()  # plugged back
        got = mon.mon._link.packets_received
        mon.step_until(
            lambda: mon.has("link-error", "reopened") and mon.mon._link.packets_received > got + 20,
            lambda k: os.write(master[0], _ap_bytes(k)),
        )
    finally:
        summary = mon.close()
        os.close(master[0])
    assert summary.link["failures"] == 1 and summary.link["reopens"] == 1
    assert summary.autopilot == (1, 1)
    assert mon.count("link-error", "reopen failed") == 1  # said once, retried quietly


def test_a_link_that_cannot_be_opened_at_start_up_is_one_line_and_status_2(tmp_path, capsys):
    """Rule: only a link that worked is retried; a device missing at start-up is a mistake the
    user must see at once (under systemd: in the journal, restarted after RestartSec)."""
    from cli.main import main

    dev = tmp_path / "ttyNOPE"
    assert main(["--conn", f"{dev}:57600", "--test-forecaster", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("companion: error: cannot open MAVLink link")


def _server(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("127.0.0.1", port))
    s.listen(1)
    s.settimeout(5)
    return s


def test_tcp_peer_gone_and_back_is_reported_and_reconnected():
    """Rule: a TCP link whose peer closes the connection (a telemetry router restarting) is a
    link error, reported, and the monitor connects again when the peer listens again. Before:
    pymavlink printed "EOF on TCP socket" and the link was dead for good."""
    srv = _server()
    port = srv.getsockname()[1]
    mon = _Monitor(f"tcp:127.0.0.1:{port}")
    conn, _ = srv.accept()
    try:
        mon.step_until(lambda: mon.has("autopilot"), lambda k: conn.sendall(_ap_bytes(k)))
        conn.close()
        srv.close()  # the peer is gone altogether: reconnecting is refused for a while
        mon.step_until(lambda: mon.has("link-error", "reopen failed"))
        assert mon.has("link-error", "closed the connection")
        srv = _server(port)  # back
        mon.step_until(lambda: mon.has("link-error", "reopened"))
        conn, _ = srv.accept()
        got = mon.mon._link.packets_received
        mon.step_until(
            lambda: mon.mon._link.packets_received > got + 20, lambda k: conn.sendall(_ap_bytes(k))
        )
    finally:
        summary = mon.close()
        conn.close()
        srv.close()
    assert summary.link["failures"] == 1 and summary.link["reopens"] == 1


def test_tcp_server_link_takes_the_next_connection_when_its_peer_leaves():
    """Rule: as a TCP server (``tcpin:``), a peer that disconnects is reported and the monitor
    listens again; the next peer to connect is heard."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    mon = _Monitor(f"tcpin:127.0.0.1:{port}")
    peer = socket.create_connection(("127.0.0.1", port), timeout=5)
    try:
        mon.step_until(lambda: mon.has("autopilot"), lambda k: peer.sendall(_ap_bytes(k)))
        peer.close()
        mon.step_until(lambda: mon.has("link-error", "reopened"))
        peer = socket.create_connection(("127.0.0.1", port), timeout=5)
        got = mon.mon._link.packets_received
        mon.step_until(
            lambda: mon.mon._link.packets_received > got + 20, lambda k: peer.sendall(_ap_bytes(k))
        )
    finally:
        summary = mon.close()
        peer.close()
    assert summary.link["failures"] == 1 and summary.autopilot == (1, 1)


def test_the_monitor_answers_the_autopilots_new_udp_source_port(monkeypatch):
    """Rule: on a listening UDP link, the companion's HEARTBEAT goes to every peer heard
    recently: when the autopilot's source port changes (a router or its link restarted) the
    new port gets it at once, and the old one, silent longer than UDP_PEER_TIMEOUT_S, no
    longer does (pymavlink alone would keep sending there for ever)."""
    import mavlink_io.connection as connection

    monkeypatch.setattr(connection, "UDP_PEER_TIMEOUT_S", 1.0)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    mon = _Monitor(f"udpin:127.0.0.1:{port}")
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for s in (a, b):
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)

    def heard(sock) -> int:
        parser, n = PacketParser(), 0
        while True:
            try:
                data = sock.recv(4096)
            except BlockingIOError:
                return n
            n += sum(
                1 for p in parser.feed(data) if p.name == "HEARTBEAT" and p.src_component == 191
            )

    try:
        mon.step_until(  # the autopilot speaks from a: the monitor answers a
            lambda: heard(a) > 0, lambda k: a.sendto(_ap_bytes(k), ("127.0.0.1", port))
        )
        heard(b)
        to_b = to_a = k = 0
        bound = time.monotonic() + 60  # a safety bound, not a timing goal
        while to_b < 4 and time.monotonic() < bound:  # the autopilot speaks from b only
            k += 1
            b.sendto(_ap_bytes(k), ("127.0.0.1", port))
            mon.mon.step()
            got_b = heard(b)
            if to_b < 2:
                heard(a)  # a is still a peer until it has been silent 1 s
            else:
                to_a += heard(a)
            to_b += got_b
        assert to_b >= 4 and to_a == 0  # from the third heartbeat on (2 s), only the new port
    finally:
        summary = mon.close()
        a.close()
        b.close()
    assert summary.autopilot == (1, 1) and summary.link["reopens"] == 0


# -- SIGKILL mid-run ---------------------------------------------------------------------------
def _lines_in(path: Path) -> int:
    return path.read_bytes().count(b"\n") if path.exists() else 0


def test_sigkill_mid_run_leaves_readable_logs_and_the_restart_keeps_them(tmp_path):
    """Rule: killed with SIGKILL, the monitor leaves its cycle log, tlog and MCAP readable up to
    their last complete record, with nothing missing before it (recordings flushed every
    0.5 s, the MCAP unchunked); restarted with the same paths (systemd Restart=on-failure) it
    keeps them as .1 files instead of overwriting them."""
    sys.path.insert(0, str(Path(__file__).parent))
    from _live_util import ENV, free_udp_port, write_config

    from companion.cyclelog import read_cycle_log
    from replay.sources import make_source

    port = free_udp_port()
    cfg = write_config(tmp_path / "m.yaml")
    log, tlog, mcap = tmp_path / "cycles.jsonl", tmp_path / "run.tlog", tmp_path / "run.mcap"
    mon_cmd = [sys.executable, "-m", "cli", "--conn", f"udpin:127.0.0.1:{port}",
               "--config", str(cfg), "--test-forecaster", "--time-scale", "6", "--quiet",
               "--log", str(log), "--record", str(tlog), "--mcap", str(mcap)]  # fmt: skip
    emu_cmd = [sys.executable, "-m", "cli", "sim", "--conn", f"udpout:127.0.0.1:{port}",
               "--seed", "89", "--speedup", "6", "--profile", "ardupilot-rover",
               "--duration", "120"]  # fmt: skip
    out, said = subprocess.DEVNULL, tmp_path / "monitor.out"
    with said.open("w") as f:
        mon = subprocess.Popen(mon_cmd, env=ENV, stdout=f, stderr=subprocess.STDOUT)
    emu = None
    try:
        deadline = time.monotonic() + 60
        while "START: listening" not in said.read_text():  # bound before the emulator talks
            assert time.monotonic() < deadline and mon.poll() is None, said.read_text()
            time.sleep(0.05)
        emu = subprocess.Popen(emu_cmd, env=ENV, stdout=out, stderr=out)
        while _lines_in(log) < 25:  # 25 cycles logged: mid-run
            assert time.monotonic() < deadline and mon.poll() is None, "monitor not cycling"
            time.sleep(0.1)
        mon.send_signal(signal.SIGKILL)
        mon.wait(10)
        with log.open() as f:
            cycles = list(read_cycle_log(f))
        assert len(cycles) >= 25 and [c["cycle"] for c in cycles] == sorted(
            {c["cycle"] for c in cycles}
        )
        samples = {k: list(make_source(p).samples()) for k, p in (("tlog", tlog), ("mcap", mcap))}
        n = min(len(v) for v in samples.values())
        assert n > 100 and samples["tlog"][:n] == samples["mcap"][:n]
        for s in samples.values():  # no hole: 10 Hz positions all the way to the kill
            ts = [x.t_ns for x in s if type(x).__name__ == "PositionFix"]
            assert max(b - a for a, b in zip(ts, ts[1:], strict=False)) < 1e9
        # the recordings reach within a flush period (0.5 s wall = 3 s simulated) of the log
        # The recordings reach the log's last cycle within a flush period (0.5 s wall = 3 s
        # simulated) and an estimator period (1 s): times relative to the first estimator
        # cycle and the first recorded sample, which are less than a second apart.
        est = [c["t_ns"] for c in cycles if c["trigger"] == "estimator"]
        rec = samples["tlog"][-1].t_ns - samples["tlog"][0].t_ns
        assert rec >= est[-1] - est[0] - 4e9
        kept = {p.name: p.read_bytes() for p in (log, tlog, mcap)}
        again = subprocess.run(mon_cmd + ["--max-seconds", "1"], env=ENV, capture_output=True,
                               text=True, timeout=60)  # fmt: skip
        assert again.returncode == 0, again.stderr[-2000:]
        for name, data in kept.items():
            p = tmp_path / name
            older = p.with_name(f"{p.stem}.1{p.suffix}")
            assert older.read_bytes() == data, f"{name}: the killed run's file was not kept"
        assert (tmp_path / "cycles.1.config.yaml").exists()
    finally:
        for p in (emu, mon):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
