"""MavlinkSession (the companion's assembled link) against the emulator, stepped by hand."""

import pytest
from emulator_harness import emulator_thread

from mavlink_io.commands import CommandTransaction, MavResult, set_mode_command
from mavlink_io.connection import free_udp_port
from mavlink_io.profiles import AutopilotProfile
from mavlink_io.samples import EstimatorOutput, PositionFix, VehicleState
from mavlink_io.session import MavlinkSession, SessionConfig
from mavlink_io.statustext import Severity
from mavlink_io.streams import MSG_GLOBAL_POSITION_INT, StreamMethod
from sim.emulator import Emulator, EmulatorConfig

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]


class _SimClock:
    """Driver clock for the session: the emulator's simulated time, in ns."""

    def __init__(self, emu):
        self.emu = emu

    def __call__(self) -> int:
        return int(self.emu.t_s * 1e9)


def test_session_learns_autopilot_requests_streams_decodes_and_commands():
    port = free_udp_port()
    emu = Emulator(
        f"udpout:127.0.0.1:{port}",
        EmulatorConfig(profile=AutopilotProfile.ARDUPILOT_ROVER, seed=9),
    )
    clock = _SimClock(emu)
    session = MavlinkSession(
        SessionConfig(
            f"udpin:127.0.0.1:{port}",
            component_id=192,
            initial_system_id=9,
            rates_hz={MSG_GLOBAL_POSITION_INT: 5.0},
        ),
        clock_ns=clock,
    )
    samples = []
    try:
        tx = None
        for i in range(200):  # 10 simulated s
            emu.step()
            res = session.poll(0.002)
            samples.extend(res.samples)
            if i == 100:
                session.send_statustext("x" * 120, Severity.NOTICE)
                tx = CommandTransaction(set_mode_command(1, 1, 4), own_system=1)
            if tx is not None:
                for ack in res.acks:
                    tx.on_ack(ack, clock())
                for out in tx.poll(clock()):
                    session.send(out)
        stats = session.stats
    finally:
        session.close()
        emu.close()
    assert stats.autopilot is not None and (
        stats.autopilot.system_id,
        stats.autopilot.component_id,
    ) == (1, 1)
    assert session.link.source_system == 1  # adopted the autopilot's system id
    assert stats.streams.method is StreamMethod.MESSAGE_INTERVAL
    assert emu.intervals_s[MSG_GLOBAL_POSITION_INT] == pytest.approx(0.2)
    assert any(isinstance(s, VehicleState) for s in samples)
    assert len([s for s in samples if isinstance(s, EstimatorOutput)]) >= 8
    fixes = [s for s in samples if isinstance(s, PositionFix)]
    assert fixes and all(f.t_ns <= clock() for f in fixes)
    assert tx.done and tx.result is MavResult.ACCEPTED and emu.summary().mode == "HOLD"
    assert [(t.text, t.src_system, t.src_component) for t in emu.received_texts] == [
        ("x" * 120, 1, 192)
    ]


def test_blocking_run_command_accepts_and_raises_naming_command_and_result():
    from mavlink_io.commands import CommandError, arm_disarm_command, run_command
    from mavlink_io.connection import MavlinkLink

    port = free_udp_port()
    emu = Emulator(f"udpout:127.0.0.1:{port}", EmulatorConfig(speedup=4.0, seed=2, duration_s=60))
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", 1, 191)
    seen = []
    with emulator_thread(emu, link):
        link.recv(2.0)  # the emulator's first packets give the udpin its peer
        assert (
            run_command(
                link, arm_disarm_command(1, 1, arm=False), on_packet=lambda p, t: seen.append(p)
            )
            is MavResult.ACCEPTED
        )
        with pytest.raises(CommandError, match=r"MAV_CMD_DO_SET_MODE failed: FAILED after 1"):
            run_command(link, set_mode_command(1, 1, 4))  # Plane has no HOLD
    assert seen  # telemetry kept flowing to the caller while waiting
    assert not emu.armed


def test_signed_session_packets_carry_a_signature_and_reach_the_autopilot(tmp_path):
    from mavlink_io.tlog import read_tlog

    port = free_udp_port()
    log = tmp_path / "signed.tlog"
    emu = Emulator(f"udpout:127.0.0.1:{port}", EmulatorConfig(seed=1), record=str(log))
    session = MavlinkSession(SessionConfig(f"udpin:127.0.0.1:{port}", signing_key=bytes(range(32))))
    try:
        for i in range(40):
            emu.step()
            session.poll(0.002)
            if i == 20:
                session.send_statustext("signed hello", Severity.INFO)
    finally:
        emu.close()
        session.close()
    assert [t.text for t in emu.received_texts] == ["signed hello"]
    with open(log, "rb") as f:
        ours = [p for _, p in read_tlog(f) if p.src_component == 191]
    assert ours and all(p.raw[2] & 0x01 for p in ours)  # incompat flag: signed
