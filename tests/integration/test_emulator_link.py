"""The emulator in its own process over UDP loopback: telemetry, streams, commands, faults."""

import subprocess
import sys

import pytest
from emulator_harness import ROOT, Companion, emulator_process, finish

from geometry import KMWH_04
from mavlink_io.commands import CommandTransaction, MavResult, set_mode_command
from mavlink_io.connection import free_udp_port
from mavlink_io.messages import CommandAck, CommandLong, Heartbeat, NamedValueFloat
from mavlink_io.samples import EstimatorOutput, GpsStatus, PositionFix, VehicleState
from mavlink_io.statustext import Severity, StatusTextSender
from mavlink_io.streams import (
    MSG_ATTITUDE,
    MSG_GLOBAL_POSITION_INT,
    StreamMethod,
    StreamRequester,
)
from mavlink_io.tlog import read_tlog

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]


def _command(comp: Companion, cmd: CommandLong, seconds: float = 5.0) -> CommandTransaction:
    import time

    tx = CommandTransaction(cmd, timeout_ns=500_000_000, attempts=5, own_system=1)

    def step():
        for out in tx.poll(time.monotonic_ns()):
            comp.link.send(out)
        for pkt in comp.packets[-50:]:
            msg = pkt.message()
            if isinstance(msg, CommandAck):
                tx.on_ack(msg, time.monotonic_ns())
        return tx.done

    comp.pump(seconds, step)
    return tx


def test_rover_streams_telemetry_acks_hold_and_brakes_to_a_stop():
    port = free_udp_port()
    comp = Companion(port)
    try:
        with emulator_process(
            "--conn",
            f"udpout:127.0.0.1:{port}",
            "--seed",
            "3",
            "--profile",
            "ardupilot-rover",
            "--speedup",
            "5",
            "--duration",
            "40",
        ) as proc:
            assert comp.pump(30, lambda: len(comp.of(PositionFix)) >= 20)
            hb = next(s for s in comp.of(VehicleState))
            assert (hb.system_id, hb.component_id, hb.vehicle_type, hb.autopilot) == (1, 1, 10, 3)
            assert hb.custom_mode == 10 and hb.armed  # AUTO, armed
            fix = comp.of(PositionFix)[-1]
            along, cte = KMWH_04.to_runway(fix.lat_deg, fix.lon_deg)
            assert 150 < along < 1400 and abs(cte) < 10
            assert comp.pump(5, lambda: len(comp.of(EstimatorOutput)) >= 2)
            for st in StatusTextSender().packets(
                "CTE breach in 2s q99.5 +0.8m " * 3, Severity.WARNING
            ):
                comp.link.send(st)
            tx = _command(comp, set_mode_command(1, 1, 4))
            assert tx.result is MavResult.ACCEPTED
            assert comp.pump(10, lambda: _stopped(comp))
            summary, out = finish(proc, 30)
    finally:
        comp.close()
    assert summary["mode"] == "HOLD" and summary["stopped_s"] is not None
    assert [c[1:] for c in summary["commands"]] == [[176, 0]]
    (text,) = summary["statustexts"]
    assert text["text"] == "CTE breach in 2s q99.5 +0.8m " * 3
    assert (text["severity"], text["src_component"]) == (4, 191)
    assert "STATUSTEXT" in out


def _stopped(comp: Companion) -> bool:
    from mavlink_io.samples import HudSample

    hud = comp.of(HudSample)
    return (
        bool(hud)
        and hud[-1].groundspeed_mps == 0.0
        and any(s.custom_mode == 4 for s in comp.of(VehicleState))
    )


def _position_rate_hz(comp: Companion, since_ms: int) -> float:
    tb = [s.time_boot_ms for s in comp.of(PositionFix) if s.time_boot_ms >= since_ms]
    return (len(tb) - 1) / ((tb[-1] - tb[0]) / 1000.0)


@pytest.mark.parametrize("old_firmware", [False, True])
def test_stream_rates_follow_requests_with_fallback_on_old_firmware(old_firmware):
    import time

    port = free_udp_port()
    comp = Companion(port)
    flags = ["--no-message-interval"] if old_firmware else []
    try:
        with emulator_process(
            "--conn",
            f"udpout:127.0.0.1:{port}",
            "--seed",
            "5",
            "--speedup",
            "5",
            "--duration",
            "60",
            *flags,
        ) as proc:
            assert comp.pump(30, lambda: len(comp.of(PositionFix)) >= 5)
            req = StreamRequester(
                1, 1, {MSG_GLOBAL_POSITION_INT: 2.0, MSG_ATTITUDE: 2.0}, ack_timeout_ns=500_000_000
            )

            def drive():
                now = time.monotonic_ns()
                for pkt in comp.packets[-20:]:
                    msg = pkt.message()
                    if isinstance(msg, CommandAck):
                        req.on_ack(msg, now)
                comp.packets.clear()
                for out in req.poll(now):
                    comp.link.send(out)
                return False

            comp.pump(2.0, drive)
            t_change = comp.of(PositionFix)[-1].time_boot_ms
            comp.pump(3.0, drive)
            rate = _position_rate_hz(comp, t_change + 500)
            proc.terminate()
            finish(proc)
    finally:
        comp.close()
    expected = StreamMethod.DATA_STREAM if old_firmware else StreamMethod.MESSAGE_INTERVAL
    assert req.stats.method is expected and req.stats.fell_back is old_firmware
    assert rate == pytest.approx(2.0, abs=0.4)  # emulator default is 10 Hz


def test_faults_are_seen_as_no_fix_garbage_and_nan_and_counted():
    port = free_udp_port()
    comp = Companion(port)
    try:
        with emulator_process(
            "--conn",
            f"udpout:127.0.0.1:{port}",
            "--seed",
            "1",
            "--speedup",
            "10",
            "--duration",
            "12",
            "--gps-dropout",
            "2:5",
            "--garbage",
            "5",
            "--estimator-nan",
            "0.5",
            "--estimator-silence",
            "6:9",
            "--packet-loss",
            "0.05",
        ) as proc:
            comp.pump(20, lambda: proc.poll() is not None)
            summary, _ = finish(proc)
    finally:
        comp.close()
    s = comp.decoder.stats
    assert s.no_fix_positions > 10  # 3 s of 10 Hz with lat = lon = 0
    assert any(g.fix_type == 1 for g in comp.of(GpsStatus))
    assert s.bad_data > 0 and summary["garbage_bursts"] > 0
    assert s.estimator_nan > 0
    assert summary["packets_dropped"] > 0
    est_ms = [p for p in comp.samples if isinstance(p, EstimatorOutput)]
    assert est_ms  # outputs before and after the silence, none inside it (checked in tlog test)


def test_record_writes_a_tlog_of_sent_and_received_packets_on_sim_time(tmp_path):
    port = free_udp_port()
    out = tmp_path / "run.tlog"
    comp = Companion(port)
    try:
        with emulator_process(
            "--conn",
            f"udpout:127.0.0.1:{port}",
            "--seed",
            "2",
            "--speedup",
            "10",
            "--duration",
            "10",
            "--estimator-silence",
            "4:7",
            "--record",
            str(out),
        ) as proc:
            assert comp.pump(30, lambda: len(comp.of(PositionFix)) > 3)
            comp.link.send(set_mode_command(1, 1, 0))
            comp.pump(20, lambda: proc.poll() is not None)
            finish(proc)
    finally:
        comp.close()
    with open(out, "rb") as f:
        records = list(read_tlog(f))
    assert records and not any(p.bad for _, p in records)
    stamps = [t for t, _ in records]
    assert stamps == sorted(stamps)
    span_s = (stamps[-1] - stamps[0]) / 1e6
    assert span_s == pytest.approx(10.0, abs=0.5)  # simulated, not wall time (about 1 s)
    kinds = {(p.name, p.src_component) for _, p in records}
    assert ("HEARTBEAT", 1) in kinds and ("GLOBAL_POSITION_INT", 1) in kinds
    assert ("HEARTBEAT", 191) in kinds and ("COMMAND_LONG", 191) in kinds  # received ones
    assert ("COMMAND_ACK", 1) in kinds
    # time_boot_ms runs on simulated time; the autopilot "booted" 30 s before the taxi run
    est_t = [
        p.message().time_boot_ms / 1000 - 30.0
        for _, p in records
        if isinstance(p.message(), NamedValueFloat)
    ]
    assert est_t and not any(4.0 <= t < 7.0 for t in est_t)
    assert any(
        isinstance(p.message(), Heartbeat) and p.message().custom_mode == 0 for _, p in records
    )


def test_companion_sim_cli_runs_the_emulator_and_rejects_bad_connection_strings():
    port = free_udp_port()
    ok = subprocess.run(
        [
            sys.executable,
            "-m",
            "cli",
            "sim",
            "--conn",
            f"udpout:127.0.0.1:{port}",
            "--seed",
            "4",
            "--speedup",
            "50",
            "--duration",
            "3",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert ok.returncode == 0, ok.stderr[-2000:]
    assert '"sim_time_s": 3.0' in ok.stdout.splitlines()[-1]
    bad = subprocess.run(
        [sys.executable, "-m", "cli", "sim", "--conn", "udp:notaport"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and "'udp:notaport'" in bad.stderr
