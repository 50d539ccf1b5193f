"""Faults a real link has, each against the live loop itself (companion.app.LiveMonitor) on an
injected clock: a scripted autopilot of hand-made packets (tests/unit/live_rig.py) or the
emulator (harness/loopback.py), over in-process links. What the monitor does about each fault is
documented in docs/FAULTS.md; the rule each test checks is in its name."""

from __future__ import annotations

import pytest
from live_rig import Rig, rig_config

from companion.app import LiveOptions
from mavlink_io import messages as m
from mavlink_io.wire import Encoder


def _pilot_texts(rig: Rig) -> list[tuple[float, int, str]]:
    return [(t, sev, text) for t, sev, text, src in rig.ap.texts if src == (1, 191)]


# -- what a ground station sees ----------------------------------------------------------------
def test_ground_station_sees_no_text_in_a_normal_start_up_an_hour_of_taxiing_and_a_shutdown():
    """Rule: with a GCS on the link (its HEARTBEAT forwarded at 1 Hz), an autopilot that boots
    without a GPS fix (dead-reckoned positions near 0 N 0 E for 3.3 s, as ArduPlane SITL) and
    an hour of nominal taxi runs back to back (17 runs), the ground station hears the
    companion's HEARTBEAT and no STATUSTEXT at all: the GCS is not bad input, acquiring a fix
    is not a glitch, a taxi run starting or ending is not news to the pilot. Before: 'Link: 5
    foreignHB' every 5 s, 'HEALTH GPS glitch rejected', 'HEALTH fusion diverged, reset' and
    two 'Taxi run N ...' texts per run."""
    # Positions at 5 Hz (ArduPilot's default SRx rate): half the cost of an hour at 10 Hz.
    rig = Rig(dead_reckon_s=3.3, pos_every=2)
    rig.run_for(60.0)
    start_up = _pilot_texts(rig)
    rig.run_for(3600.0)
    nominal = _pilot_texts(rig)[len(start_up) :]
    before_stop = len(rig.ap.texts)
    summary = rig.close()  # SIGTERM ends the run through stop() the same way
    shutdown = rig.ap.texts[before_stop:]
    counts = {"start-up": len(start_up), "nominal hour": len(nominal), "shutdown": len(shutdown)}
    assert counts == {"start-up": 0, "nominal hour": 0, "shutdown": 0}, (start_up, nominal)
    assert summary.cycles >= 3600  # it was monitoring all along (1 Hz estimator)
    started = [a for a in summary.alerts if a.kind == "episode" and "started" in a.text]
    assert len(started) == 17  # 3660 s / 220 s: the runs were seen, logged, not broadcast
    assert summary.bad_input["peer_heartbeats"] >= 3600 and summary.link["peers"] == 1
    assert summary.heartbeats_sent >= 3600  # the GCS sees the companion alive, once a second
    assert [e for e in rig.events if e[1] == "peer"] == [
        (1.0, "peer", "system 255 component 190 type 6")
    ]  # logged once


# -- identity: the autopilot we command ------------------------------------------------------
def _foreign_heartbeats(rig: Rig, system: int, seconds: float, mav_type: int = 10) -> None:
    enc = Encoder(system, 1)
    for _ in range(int(seconds)):
        rig.mon_link._inbox.append(enc.encode(m.Heartbeat(mav_type, 3, 129, 4, 4)))
        rig.run_for(1.0)


def test_first_autopilot_stays_the_target_when_it_falls_silent_and_another_vehicle_speaks():
    """Rule: the autopilot learnt first is the only one commanded: a second vehicle (or a
    forged heartbeat) heard while ours is silent does not take over our HOLD. Before: after
    3 s of silence the monitor followed system 42 and sent its commands there."""
    from mavlink_io.wire import PacketParser

    rig = Rig()
    rig.run_for(20.0)
    sent = []  # everything the monitor sends from now on
    send = rig.mon_link.send_raw
    rig.mon_link.send_raw = lambda data, record=True: (sent.append(data), send(data, record))
    rig.ap.silent = True  # our autopilot's link goes quiet...
    _foreign_heartbeats(rig, 42, 10.0)  # ...while another vehicle talks
    summary = rig.close()
    assert summary.autopilot == (1, 1)
    pkts = PacketParser().feed(b"".join(sent))
    targets = {
        p.fields()["target_system"]
        for p in pkts
        if p.name in ("COMMAND_LONG", "REQUEST_DATA_STREAM")
    }
    assert targets == {1}  # stream requests again and again, to our autopilot only
    assert {(p.src_system, p.src_component) for p in pkts} == {(1, 191)}
    assert summary.link["retargets"] == 0 and summary.link["other_vehicles"] == 1
    assert [e[2] for e in rig.kinds("other-vehicle")] == ["system 42 component 1 ignored"]
    assert not [e for e in rig.kinds("autopilot") if "follow" in e[2]]


def test_following_another_vehicle_is_explicit_announced_to_the_pilot_and_logged():
    """Rule: with ``mavlink.follow_new_autopilot`` the monitor follows the next vehicle heard
    after 3 s of silence, says so on the link (WARNING) and in the log."""
    rig = Rig(options=LiveOptions(conn="mem:companion", follow_new_autopilot=True))
    rig.run_for(20.0)
    rig.ap.silent = True
    _foreign_heartbeats(rig, 42, 6.0)
    summary = rig.close()
    assert summary.autopilot == (42, 1) and summary.link["retargets"] == 1
    follow = [e for e in rig.kinds("autopilot") if "follows" in e[2]]
    assert follow and follow[0][2] == "Monitor now follows system 42 (system 1 silent)"


def test_a_pinned_system_id_is_monitored_even_when_another_vehicle_is_heard_first():
    """Rule: ``mavlink.autopilot_sysid`` pins the autopilot: a vehicle heard before it (system
    7) is ignored, never learnt, never commanded."""
    cfg = rig_config(autopilot_sysid=1)
    rig = Rig(cfg, LiveOptions(conn="mem:companion", system_id=1))
    enc = Encoder(7, 1)
    for _ in range(3):
        rig.mon_link._inbox.append(enc.encode(m.Heartbeat(10, 3, 129, 4, 4)))
    rig.run_for(10.0)
    summary = rig.close()
    assert summary.autopilot == (1, 1)
    assert summary.bad_input["foreign_heartbeats"] >= 3


def rig_config_rejects_following_a_new_autopilot_when_one_is_pinned():
    from companion.config import config_from_dict
    from companion.errors import ConfigError

    with pytest.raises(ConfigError, match="follow_new_autopilot"):
        config_from_dict(
            {"version": 1, "mavlink": {"autopilot_sysid": 1, "follow_new_autopilot": True}}
        )


# -- reboot and link loss ----------------------------------------------------------------------
def test_autopilot_reboot_is_detected_and_every_stream_requested_again():
    """Rule: time_boot_ms and sequence numbers restarting mean a reboot (its stream rates are
    back to the defaults): every stream is requested again at once, the identity is kept."""
    rig = Rig()
    rig.run_for(30.0)
    asked = rig.ap.stream_requests
    rig.ap.reboot()
    rig.run_for(5.0)
    summary = rig.close()
    assert summary.link["reboots"] == 1 and summary.autopilot == (1, 1)
    (reboot,) = rig.kinds("reboot")
    assert reboot[2].startswith("time_boot_ms ")
    assert rig.ap.stream_requests >= asked + 6  # the six streams, asked again
    assert summary.link["retargets"] == 0


@pytest.mark.parametrize("loss_s", [1.0, 10.0, 60.0])
def test_link_loss_and_recovery(loss_s):
    """Rule: a dead link (nothing either way) for 1 s passes without a loss event; 10 s and
    60 s are a loss ('heartbeat lost' after 3 s), with telemetry stale and the estimator
    silent raised; on recovery the streams are requested again, health returns to OK, the
    same autopilot is kept and monitoring resumes. The monitor never stops."""
    rig = Rig()
    rig.run_for(30.0)
    rig.mon_link.down = True
    rig.run_for(loss_s)
    rig.mon_link.down = False
    asked = rig.ap.stream_requests
    cycles = rig.monitor.cycles
    rig.run_for(20.0)
    summary = rig.close()
    assert summary.autopilot == (1, 1) and summary.link["retargets"] == 0
    assert summary.health_final == "ok"
    assert rig.monitor.cycles >= cycles + 19  # the 1 Hz estimator is being monitored again
    lost = [e for e in rig.kinds("link") if "lost" in e[2]]
    if loss_s < 3.0:
        assert lost == [] and summary.link["losses"] == 0
        return
    assert summary.link["losses"] == 1
    assert lost[0][0] == pytest.approx(30.0 + 3.0, abs=0.2)  # last heartbeat at 30.0 s
    assert {"telemetry_stale", "estimator_silent"} <= set(summary.health_issues_seen)
    assert rig.ap.stream_requests >= asked + 6  # regained: every stream asked again


def test_a_link_error_mid_run_is_reported_and_the_link_reopened():
    """Rule: a failing link (a serial adapter pulled: its reads raise) does not end the monitor:
    it reports, keeps its health going (the estimator goes silent), retries every second, and
    when the device is back it reopens and hears the autopilot again. Before: MavlinkIOError
    left the loop and the monitor exited."""
    from companion.app import load_forecasters
    from harness.loopback import Loopback
    from mavlink_io.profiles import AutopilotProfile
    from sim.emulator_config import EmulatorConfig

    cfg = rig_config()
    fc, _ = load_forecasters(cfg, test_forecaster=True)
    ev = []
    lb = Loopback(
        cfg,
        fc,
        EmulatorConfig(seed=89, profile=AutopilotProfile.ARDUPILOT_ROVER),
        on_event=lambda t, k, d: ev.append((t / 1e9, k, d)),
    )
    lb.run_for(10.0)
    lb.unplug()
    lb.run_for(5.0)
    lb.replug()
    cycles = lb.monitor.cycles
    lb.run_for(10.0)
    summary = lb.close()
    errors = [d for _t, k, d in ev if k == "link-error"]
    assert "device disconnected" in errors[0] and "reopening every 1 s" in errors[0]
    assert any("reopen failed" in d for d in errors)  # retried while unplugged, said once
    assert errors[-1].endswith("reopened") and summary.link["reopens"] == 1
    assert summary.link["failures"] == 1 and summary.autopilot == (1, 1)
    assert lb.monitor.cycles >= cycles + 8 and summary.health_final == "ok"
    assert "estimator_silent" in summary.health_issues_seen


# -- taxi runs ---------------------------------------------------------------------------------
def test_two_taxi_runs_in_one_session_each_get_their_hold():
    """Rule: the action is re-armed by the new taxi run itself (the cycle's typed episode), so
    a second violating run in one session is stopped too."""
    from companion.app import load_forecasters
    from harness.loopback import Loopback
    from mavlink_io.profiles import AutopilotProfile
    from sim.emulator_config import EmulatorConfig, FaultConfig
    from sim.scenarios import sample_scenarios

    cfg = rig_config()
    fc, _ = load_forecasters(cfg, test_forecaster=True)
    seed = 53  # the estimator locks onto a parallel line: |cte| >= 5 m at ~44 s
    lb = Loopback(cfg, fc, EmulatorConfig(seed=seed, profile=AutopilotProfile.ARDUPILOT_ROVER))
    lb.run_taxi()
    first = lb.emulator.summary()
    lb.rest(5.0)  # stopped: the monitor ends run 0
    # The aircraft is taken back to the threshold with its GPS off (8 s without a fix).
    back = FaultConfig(gps_dropouts=((0.0, 8.0),))
    lb.next_run(sample_scenarios(1, seed)[0], seed, back, continue_lateral=False)
    lb.run_taxi()
    second = lb.emulator.summary()
    summary = lb.close()
    accepted = [a for a in summary.actions if a.result is not None and a.result.name == "ACCEPTED"]
    assert len(accepted) == 2
    for run in (first, second):
        assert run.stopped_s is not None and run.first_cte_violation_s is None
    assert [t for _t, _sev, t in lb.gcs.texts_from((1, 191)) if "accepted" in t] == [
        "Action HOLD accepted",
        "Action HOLD accepted",
    ]


def test_dispatcher_rearms_on_a_new_taxi_run_without_reading_alert_text():
    """Rule: a new run (``result.episode`` active with a new index) re-arms the action, with or
    without an episode alert and whatever its text. Before: only the live app re-armed, on
    the substring "started" of an alert text."""
    from companion.actions import ActionDispatcher, RecordingTransport
    from companion.decisions import (
        ActionRequest,
        CycleResult,
        CycleTrigger,
        EpisodeInfo,
        HealthReport,
        HealthState,
        Requirement,
    )
    from mavlink_io.messages import CommandAck
    from mavlink_io.profiles import AutopilotProfile, StopAction

    tr = RecordingTransport(lambda cmd, t: CommandAck(int(cmd.command), 0, 1, 191))
    d = ActionDispatcher(tr, AutopilotProfile.ARDUPILOT_ROVER, StopAction.HOLD, target=(1, 1))
    health = HealthReport(HealthState.OK, ())
    for run in (0, 1):
        ep = EpisodeInfo(True, run, 0, None, float("nan"), True)
        req = ActionRequest(run, Requirement.CTE, "persists")
        r = CycleResult(
            run, run, CycleTrigger.ESTIMATOR, None, None, (), (), (), (), (req,), health, ep
        )
        d.handle(r, run)
        d.poll(run)
        tr.deliver_acks(d, run)
    assert [o.result.name for o in d.outcomes] == ["ACCEPTED", "ACCEPTED"]


def test_a_reboot_needs_a_time_base_that_holds_not_one_odd_time_boot_ms():
    """Rule: one message with a corrupt or forged time_boot_ms (0, 2^32 - 1, random) neither
    fakes a reboot nor moves the time base; three agreeing messages behind it are a reboot;
    a jump forward (a gap in the link) is not."""
    from companion.live_link import AutopilotWatch

    w = AutopilotWatch(None, False, 3_000_000_000)
    events = []
    tb = 600_000
    for i, odd in enumerate([0, 4_294_967_295, 123, 9_999_999, 1, 4_000_000_000] * 20):
        for _ in range(5):
            tb += 100
            events += w.on_boot_ms(tb)
        events += w.on_boot_ms(odd if i % 2 else tb - 50_000)
    assert events == [] and w.reboots == 0
    tb += 120_000  # 2 minutes without a message
    for _ in range(5):
        tb += 100
        events += w.on_boot_ms(tb)
    assert events == []
    boot = 3_000  # rebooted: 3 s after boot
    for k in range(3):
        events += w.on_boot_ms(boot + 100 * k)
    assert [e.kind for e in events] == ["reboot"] and events[0].restart_streams
