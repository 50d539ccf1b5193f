"""The SITL ground station across an autopilot reboot (sim/sitl_gcs.py), over UDP loopback.

Rule: what the ground station heard in the boot before a reboot does not stand for this boot.
After ArduPilot's reboot the EKF needs ~39 simulated s to use GPS again; the previous boot's
"EKF3 IMU0 is using GPS" satisfied the driver's wait, the taxi run started before the EKF had
GPS, and ArduRover's speed loop drove 8-16 m/s in circles (tests/sitl/test_link_events.py).
"""

from __future__ import annotations

import time

import pytest

from mavlink_io.connection import free_udp_port
from sim.sitl_gcs import GroundStation, SitlTimeout

EKF_TEXT = b"EKF3 IMU0 is using GPS"


@pytest.fixture
def pair():
    port = free_udp_port()
    gcs = GroundStation(f"udpin:127.0.0.1:{port}")
    # the 'autopilot': plain pymavlink (SIMSTATE is a message our mavlink_io only receives)
    from pymavlink import mavutil

    autopilot = mavutil.mavlink_connection(
        f"udpout:127.0.0.1:{port}", source_system=1, source_component=1
    )
    yield gcs, autopilot.mav
    autopilot.close()
    gcs.close()


def _hear(gcs: GroundStation, mav, *msgs) -> None:
    """Send ``msgs`` (pymavlink messages) from the 'autopilot' and pump until the ground
    station has them all."""
    before = gcs.packets
    for msg in msgs:
        mav.send(msg)
    end = time.monotonic() + 5.0
    while gcs.packets < before + len(msgs) and time.monotonic() < end:
        gcs.pump(0.05)
    assert gcs.packets >= before + len(msgs), "loopback packets not received"


def _att(mav, boot_ms: int):
    return mav.attitude_encode(boot_ms, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0)


def _text(mav):
    return mav.statustext_encode(6, EKF_TEXT)


def _simstate(mav):
    return mav.simstate_encode(0.0, 0.0, 0.5, 0, 0, 0, 0, 0, 0, 471968900, -1193326000)


def test_a_reboot_forgets_the_pose_and_marks_the_new_boot(pair):
    gcs, ap = pair
    _hear(gcs, ap, _att(ap, 100_000), _simstate(ap))
    assert gcs.pose is not None and gcs.boot_sim_s == 0.0
    _hear(gcs, ap, _att(ap, 500))  # time_boot_ms went back: a reboot
    assert gcs.reboots == 1
    assert gcs.boot_sim_s == pytest.approx(100.0)  # the sim time the new boot was seen at
    assert gcs.sim_s == pytest.approx(100.5)  # sim time keeps increasing across the reboot
    assert gcs.pose is None  # the previous boot's pose does not stand for this one


def test_a_text_of_the_previous_boot_does_not_satisfy_a_wait_in_this_one(pair):
    gcs, ap = pair
    _hear(gcs, ap, _att(ap, 100_000), _text(ap))
    assert gcs.wait_text("is using GPS", sim_s=1.0, wall_s=1.0).t_s == pytest.approx(100.0)
    _hear(gcs, ap, _att(ap, 500))
    with pytest.raises(SitlTimeout):
        gcs.wait_text("is using GPS", sim_s=1.0, wall_s=0.5, after_s=gcs.boot_sim_s)
    _hear(gcs, ap, _att(ap, 40_000), _text(ap))
    t = gcs.wait_text("is using GPS", sim_s=1.0, wall_s=1.0, after_s=gcs.boot_sim_s)
    assert t.t_s == pytest.approx(140.0)


def test_a_text_wait_that_times_out_says_what_it_heard_and_in_which_boot(pair):
    """Rule (GroundStation.wait_text): the timeout names when the text was heard (or that it
    never was), the boundary it had to pass, and the boot it was waiting in."""
    gcs, ap = pair
    with pytest.raises(SitlTimeout, match=r"heard at sim s never; reboots 0"):
        gcs.wait_text("is using GPS", sim_s=1.0, wall_s=0.3)
    _hear(gcs, ap, _att(ap, 100_000), _text(ap), _att(ap, 500))  # heard, then a reboot
    with pytest.raises(SitlTimeout, match=r"after sim 100 s; heard at sim s \[100\.0\]; reboots 1"):
        gcs.wait_text("is using GPS", sim_s=1.0, wall_s=0.3, after_s=gcs.boot_sim_s)
