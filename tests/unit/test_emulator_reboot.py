"""The emulator's autopilot reboot: silent while it lasts, then time_boot_ms restarts from 0.

Found by bench.soak (24 simulated hours, a reboot in 1 run of 10): a garbage burst during the
silence, or a new taxi run started while the reboot was in progress, encoded GLOBAL_POSITION_INT
with a negative time_boot_ms, and the emulator raised struct.error out of its step."""

from __future__ import annotations

from mavlink_io.memlink import memory_pair
from sim.emulator import Emulator
from sim.emulator_config import EmulatorConfig, FaultConfig
from sim.scenarios import sample_scenarios


def _emulator(faults: FaultConfig):
    ap_end, peer = memory_pair("mem:autopilot", "mem:peer", (1, 1), (1, 191))

    def link(conn, system, component, recorder=None):
        ap_end.recorder = recorder
        return ap_end

    return Emulator("mem:autopilot", EmulatorConfig(seed=3, faults=faults), link_factory=link), peer


def _boot_times(peer) -> list[int]:
    from mavlink_io.messages import GlobalPositionInt

    out = []
    for pkt in peer.recv():
        msg = pkt.message()
        if isinstance(msg, GlobalPositionInt):
            out.append(msg.time_boot_ms)
    return out


def _step(em, peer, seconds: float) -> list[int]:
    """Step ``seconds``; the time_boot_ms of every GLOBAL_POSITION_INT the peer received."""
    got = []
    for _ in range(int(round(seconds / em.world.config.dt_s))):
        em.step()
        got += _boot_times(peer)
    return got


def test_a_reboot_is_silent_even_with_garbage_and_restarts_the_clock():
    # Rule: nothing at all goes out while the autopilot reboots (no garbage either), and
    # afterwards time_boot_ms counts again from about 0.
    em, peer = _emulator(FaultConfig(reboots=(5.0,), reboot_s=2.0, garbage_hz=40.0))
    before = _step(em, peer, 4.9)
    assert _step(em, peer, 1.9) == []  # 5.0 .. 6.8: silent
    after = _step(em, peer, 2.5)
    assert before and after and min(after) >= 0 and min(after) < 2500


def test_a_taxi_run_started_during_a_reboot_waits_for_its_end():
    # Rule: the reboot goes on in the new run's time: still silent, then a clock from 0 (it
    # raised struct.error: a negative time_boot_ms).
    em, peer = _emulator(FaultConfig(reboots=(5.0,), reboot_s=2.0))
    _step(em, peer, 5.5)  # 0.5 s into the 2 s reboot
    em.next_run(sample_scenarios(1, 11)[0], 11, FaultConfig())
    assert _step(em, peer, 1.0) == []  # 1.5 s into the reboot
    after = _step(em, peer, 2.5)
    assert after and min(after) >= 0
