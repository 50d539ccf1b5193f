"""What the emulated autopilot does with a mode change or disarm (stepped by hand, loopback)."""

import math

import pytest

from companion.scenario import CloudCover, PeriodOfDay, Scenario
from mavlink_io.commands import arm_disarm_command, set_mode_command
from mavlink_io.connection import MavlinkLink, free_udp_port
from mavlink_io.messages import CommandAck
from mavlink_io.profiles import AutopilotProfile
from sim.emulator import Emulator, EmulatorConfig

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

# Starts 4 m left of the centerline with the nose 8 deg further left.
DRIFTING = Scenario(PeriodOfDay.NIGHT, CloudCover.HIGH, 4.0, math.radians(8.0))


def _pair(profile, **kw):
    port = free_udp_port()
    comp = MavlinkLink(f"udpin:127.0.0.1:{port}", 1, 191)
    cfg = EmulatorConfig(profile=profile, scenario=DRIFTING, seed=11, **kw)
    emu = Emulator(f"udpout:127.0.0.1:{port}", cfg)
    emu.step()  # the emulator speaks first, so the companion's udpin learns its address
    comp.recv(0.5)
    return emu, comp


def _acks(comp):
    return [p.message() for p in comp.recv(0.2) if isinstance(p.message(), CommandAck)]


def _step_for(emu, seconds):
    for _ in range(round(seconds / emu.world.config.dt_s)):
        emu.step()


def test_plane_manual_pilot_takes_over_after_reaction_time_and_steers_back():
    emu, comp = _pair(AutopilotProfile.ARDUPILOT_PLANE, pilot_reaction_s=1.5)
    try:
        comp.send(set_mode_command(1, 1, 0))
        _step_for(emu, 0.2)
        assert [(a.command, a.result) for a in _acks(comp)] == [(176, 0)]
        t_cmd = emu.mode_changes[0][0]
        _step_for(emu, 1.0)
        assert emu.pilot_took_over_s is None  # still reacting
        _step_for(emu, 1.0)
        assert emu.pilot_took_over_s == pytest.approx(t_cmd + 1.5, abs=0.06)
        _step_for(emu, 40.0)
        assert abs(float(emu.world.cte_m[0])) < 1.0  # steered back on the TRUE position
        assert emu.summary().mode == "MANUAL"
    finally:
        emu.close()
        comp.close()


def test_disarm_cuts_throttle_and_coasts_to_a_stop_as_arduplane():
    emu, comp = _pair(AutopilotProfile.ARDUPILOT_PLANE)
    try:
        comp.send(arm_disarm_command(1, 1, arm=False))
        _step_for(emu, 0.2)
        assert [(a.command, a.result) for a in _acks(comp)] == [(400, 0)]
        assert not emu.armed
        _step_for(emu, 5.0)  # ArduPlane coasts (tau 2.95 s, sim/stops.py): still rolling
        assert 0.3 < float(emu.world.speed_mps[0]) < 1.5
        _step_for(emu, 15.0)
        assert float(emu.world.speed_mps[0]) == 0.0 and emu.summary().stopped_s is not None
    finally:
        emu.close()
        comp.close()


def test_unknown_mode_is_refused_and_nothing_changes():
    emu, comp = _pair(AutopilotProfile.ARDUPILOT_PLANE)
    try:
        comp.send(set_mode_command(1, 1, 4))  # HOLD exists on Rover, not on Plane
        _step_for(emu, 0.2)
        assert [(a.command, a.result) for a in _acks(comp)] == [(176, 4)]  # FAILED
        assert emu.mode_changes == [] and not emu.world.brake[0]
    finally:
        emu.close()
        comp.close()


def test_command_for_another_system_is_ignored():
    emu, comp = _pair(AutopilotProfile.ARDUPILOT_ROVER)
    try:
        comp.send(set_mode_command(7, 1, 4))
        _step_for(emu, 0.2)
        assert _acks(comp) == [] and emu.mode_changes == []
    finally:
        emu.close()
        comp.close()


def test_same_seed_gives_the_same_run_and_matches_the_offline_world():
    from sim.world import TaxiWorld

    runs = []
    for _ in range(2):
        emu = Emulator(f"udpout:127.0.0.1:{free_udp_port()}", EmulatorConfig(seed=21))
        try:
            _step_for(emu, 20.0)
            runs.append(
                (float(emu.world.cte_m[0]), float(emu.world.he_rad[0]), emu.telemetry.boot_ms())
            )
        finally:
            emu.close()
    assert runs[0] == runs[1]
    # the same world the offline `companion sim --seed 21` simulates, bit for bit
    from sim.episode import make_scenario

    world = TaxiWorld([make_scenario(21)], seed=21, indices=[0])
    for _ in range(400):
        world.step()
    assert (float(world.cte_m[0]), float(world.he_rad[0])) == runs[0][:2]


def test_plane_refuses_unforced_disarm_while_moving_but_accepts_a_forced_one():
    emu, comp = _pair(AutopilotProfile.ARDUPILOT_PLANE, refuse_disarm_above_mps=3.0)
    try:
        comp.send(arm_disarm_command(1, 1, arm=False))
        _step_for(emu, 0.2)
        assert [(a.command, a.result) for a in _acks(comp)] == [(400, 4)]  # FAILED
        assert emu.armed
        comp.send(arm_disarm_command(1, 1, arm=False, force=True))
        _step_for(emu, 0.2)
        assert [(a.command, a.result) for a in _acks(comp)] == [(400, 0)]
        assert not emu.armed
    finally:
        emu.close()
        comp.close()
