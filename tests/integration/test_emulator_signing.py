"""MAVLink 2 signing between the companion and the emulator as a signing autopilot
(`companion sim --signing-key FILE`): the same key interoperates, a missing or different key is
refused and counted, and a bad key file is a one-line error.

Ground truth is the emulator's final summary (``rejected_unsigned``,
``rejected_bad_signature``, commands handled, mode changes); the companion side is either the
live monitor (two processes, _live_util.run_live) or a bare mavlink_io link in this process.
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from _live_util import ENV, run_live, write_config
from emulator_harness import ROOT, emulator_thread

from mavlink_io import messages as m
from mavlink_io.commands import CommandError, run_command, set_mode_command
from mavlink_io.connection import MavlinkLink, free_udp_port
from mavlink_io.profiles import AutopilotProfile
from mavlink_io.signing import sign_encoder
from mavlink_io.statustext import Severity
from mavlink_io.tlog import read_tlog
from mavlink_io.wire import Encoder
from sim.emulator import Emulator, EmulatorConfig

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

KEY = bytes(range(32))
OTHER_KEY = bytes(range(100, 132))
VIOLATING_SEED = (
    70  # as test_live_monitor: the estimator locks onto a parallel line, |cte| >= 5 m ~36 s
)
HOLD = 4  # Rover custom mode
MSG_STATUSTEXT = 253


def _key_file(path, key: bytes, raw: bool = False):
    """A key file in either form the loader takes: 32 raw bytes or 64 hex digits."""
    if raw:
        path.write_bytes(key)
    else:
        path.write_text(key.hex() + "\n")
    return path


def _config(tmp_path, key_file=None):
    cfg = write_config(tmp_path / "m.yaml", "ardupilot-rover", he=False)
    if key_file is not None:
        cfg.write_text(cfg.read_text() + f"mavlink: {{signing_key: {key_file}}}\n")
    return cfg


def _live_against_signing_emulator(tmp_path, emu_key, mon_key, duration_s=55.0, **kw):
    """The live monitor (key ``mon_key`` or none) beside the emulator signing with ``emu_key``."""
    return run_live(
        tmp_path,
        VIOLATING_SEED,
        duration_s,
        _config(tmp_path, mon_key),
        emulator_args=("--signing-key", str(emu_key)),
        **kw,
    )


def _signed(raw: bytes) -> bool:
    return raw[0] == 0xFD and bool(raw[2] & 0x01)


def test_same_key_monitor_hold_is_acked_accepted_and_stops_the_rover(tmp_path):
    key = _key_file(tmp_path / "key.hex", KEY)
    tlog = tmp_path / "monitor.tlog"
    run = _live_against_signing_emulator(tmp_path, key, key, monitor_args=("--record", str(tlog)))
    emu, mon = run.emulator, run.monitor
    assert emu["signing"] is True
    assert emu["rejected_unsigned"] == 0 and emu["rejected_bad_signature"] == 0
    assert (176, 0) in {(c, r) for _t, c, r in emu["commands"]}  # DO_SET_MODE ACCEPTED
    assert [name for _t, name in emu["mode_changes"]] == ["HOLD"]
    assert emu["stopped_s"] is not None and emu["first_cte_violation_s"] is None
    assert mon["actions"][0]["result"] == "ACCEPTED" and mon["autopilot"] == [1, 1]
    assert "Action HOLD accepted" in [t["text"] for t in emu["statustexts"]]
    with open(tlog, "rb") as f:
        packets = [p for _t, p in read_tlog(f)]
    theirs = [p for p in packets if p.src_component == 1]
    ours = [p for p in packets if p.src_component == 191]
    assert theirs and ours and not any(p.bad for p in packets)
    assert all(_signed(p.raw) for p in theirs + ours)  # both directions carry a signature


def test_unsigned_monitor_is_refused_counted_and_its_hold_times_out(tmp_path):
    key = _key_file(tmp_path / "key.hex", KEY)
    run = _live_against_signing_emulator(tmp_path, key, None)
    emu, mon = run.emulator, run.monitor
    # A keyless pymavlink parser ignores signatures: the monitor hears the autopilot, alerts
    # (a WARNING, or at once the CRITICAL when the stop is due) and commands HOLD, but the
    # signing autopilot drops every packet it sends.
    assert mon["autopilot"] == [1, 1] and mon["warnings"] + mon["criticals"] >= 1
    assert mon["heartbeats_sent"] >= 3 and mon["stream_requests"] >= 1
    assert emu["rejected_unsigned"] == emu["packets_received"] >= 10  # all it got: refused
    assert emu["rejected_bad_signature"] == 0
    assert emu["commands"] == [] and emu["mode_changes"] == [] and emu["statustexts"] == []
    act = mon["actions"][0]
    assert act["result"] == "TIMEOUT" and act["attempts"] == 3 and not act["suppressed"]
    assert emu["first_cte_violation_s"] is not None  # nothing stopped the rover
    assert "HOLD TIMEOUT" in run.monitor_out.strip().splitlines()[-1]
    # ... and the operator is told when it happens, not only in the final summary line
    live = [ln for ln in run.monitor_out.splitlines() if "ACTION: HOLD TIMEOUT" in ln]
    assert live and "signing-key mismatch?" in live[0]


def test_wrong_key_monitor_never_hears_the_autopilot_and_its_packets_are_refused(tmp_path):
    emu_key = _key_file(tmp_path / "key.bin", KEY, raw=True)
    mon_key = _key_file(tmp_path / "other.hex", OTHER_KEY)
    run = _live_against_signing_emulator(tmp_path, emu_key, mon_key, duration_s=20.0)
    emu, mon = run.emulator, run.monitor
    # Every emulator packet fails the monitor's own check: counted as bad input, and with no
    # telemetry the monitor goes blind (health WARNINGs), never learns the autopilot, never acts.
    assert mon["autopilot"] is None and mon["warnings"] == 0 and mon["actions"] == []
    assert mon["bad_input"]["bad_data"] > 100
    # named as a signature problem, in the summary and in the periodic bad-input line
    assert mon["bad_input"]["bad_signatures"] == mon["bad_input"]["bad_data"]
    assert "bad-signature (key?)" in run.monitor_out
    assert mon["health_final"] == "blind" and "telemetry_stale" in mon["health_issues_seen"]
    # Its health WARNINGs and bad-input NOTICEs carry the other key: refused as bad signatures.
    assert emu["rejected_bad_signature"] == emu["packets_received"] >= 1
    assert emu["rejected_unsigned"] == 0
    assert emu["statustexts"] == [] and emu["commands"] == [] and emu["mode_changes"] == []


def test_wrong_key_mode_command_is_not_acknowledged_and_mode_stays(tmp_path):
    port = free_udp_port()
    cfg = EmulatorConfig(
        profile=AutopilotProfile.ARDUPILOT_ROVER,
        seed=2,
        speedup=4.0,
        duration_s=60,
        signing_key=KEY,
    )
    emu = Emulator(f"udpout:127.0.0.1:{port}", cfg)
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", 1, 191)
    link.setup_signing(OTHER_KEY)
    with emulator_thread(emu, link):
        assert link.recv(2.0)  # refused packets still give the udpin its peer
        with pytest.raises(CommandError, match=r"MAV_CMD_DO_SET_MODE failed: TIMEOUT after 3"):
            run_command(link, set_mode_command(1, 1, HOLD), timeout_s=0.3)
    s = emu.summary()
    assert s.rejected_bad_signature == 3 and s.rejected_unsigned == 0
    assert s.commands == () and s.mode == "AUTO" and s.mode_changes == ()


def test_signed_packet_accepted_once_unsigned_and_wrong_key_dropped_and_do_not_lock_us_out():
    port = free_udp_port()
    emu = Emulator(f"udpout:127.0.0.1:{port}", EmulatorConfig(seed=1, signing_key=KEY))
    good = MavlinkLink(f"udpin:127.0.0.1:{port}", 1, 191)
    good.setup_signing(KEY)
    received = []
    try:
        for _ in range(10):  # the emulator's first packets give the udpin its peer
            emu.step()
            received += good.recv(0.002)
        text = m.StatusText(int(Severity.INFO), b"signed")
        raw = good.send(text)
        good.send_raw(raw)  # the same bytes again: a replayed timestamp
        good.send_raw(Encoder(1, 192).encode(text))  # unsigned
        # Another key under our own identity, with a later timestamp: refused, and (as in
        # ArduPilot, unlike bare pymavlink) it must not lock our next packet out.
        wrong = Encoder(1, 191)
        sign_encoder(wrong, OTHER_KEY)
        good.send_raw(wrong.encode(text))
        good.send_raw(b"\xfd\x09\x00garbage-not-a-packet")
        good.send(m.StatusText(int(Severity.INFO), b"after"))
        for _ in range(10):
            emu.step()
            received += good.recv(0.002)
    finally:
        emu.close()
        good.close()
    s = emu.summary()
    assert [t.text for t in emu.received_texts] == ["signed", "after"]
    assert s.rejected_bad_signature == 2 and s.rejected_unsigned == 1  # garbage is not signing
    assert received and all(_signed(p.raw) and not p.bad for p in received)


def test_without_a_key_unsigned_and_signed_packets_are_both_accepted():
    port = free_udp_port()
    emu = Emulator(f"udpout:127.0.0.1:{port}", EmulatorConfig(seed=1))
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", 1, 191)
    try:
        for i in range(30):
            emu.step()
            link.recv(0.002)
            if i == 10:
                link.send(m.StatusText(int(Severity.INFO), b"plain"))
                link.setup_signing(KEY)
                link.send(m.StatusText(int(Severity.INFO), b"signed"))
    finally:
        emu.close()
        link.close()
    s = emu.summary()
    assert [t.text for t in emu.received_texts] == ["plain", "signed"]
    assert not s.signing and s.rejected_unsigned == s.rejected_bad_signature == 0


@pytest.mark.parametrize(
    ("content", "expect"),
    [(None, "cannot read"), (b"0123abcd\n", "expected 32 raw bytes or 64 hex digits")],
)
def test_bad_signing_key_file_exits_2_with_one_stderr_line(tmp_path, content, expect):
    path = tmp_path / "key.bin"
    if content is not None:
        path.write_bytes(content)
    cmd = [sys.executable, "-m", "cli", "sim", "--conn"]
    cmd += [f"udpout:127.0.0.1:{free_udp_port()}", "--signing-key", str(path)]
    p = subprocess.run(cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0] and str(path) in lines[0], p.stderr
    assert p.stdout == ""  # refused before the emulator started
