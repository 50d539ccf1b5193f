"""The monitor against an autopilot that goes silent and one that reboots: it notices, and it
recovers without being restarted (telemetry at the rates it asks for again, forecasts again).

The autopilot's silence is real: SITL frozen (SIGSTOP) and resumed; the reboot is ArduPilot's
own (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN from the ground station), which resets its stream rates
and its clock. One companion process watches through both, as a user leaves it running; the
module fixture drives the sequence once and the tests read what it recorded.
"""

from __future__ import annotations

import json
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from sim.sitl_gcs import SitlTimeout
from sim.sitl_session import (
    GCS_RATES_HZ,
    RUN_UP_M,
    Companion,
    bench_scenarios,
    companion_command,
    prepare_vehicle,
    write_monitor_config,
)

pytestmark = [pytest.mark.sitl, pytest.mark.timeout(420)]

REBOOT = 246  # MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN


def _wait_line(comp: Companion, fragment: str, since: int, wall_s: float, gcs=None) -> int:
    """Index of the first companion output line after ``since`` containing ``fragment``
    (case-insensitive), pumping the ground station meanwhile; -1 after ``wall_s``."""
    end = time.monotonic() + wall_s
    frag = fragment.lower()
    while time.monotonic() < end:
        for i in range(since, len(comp.lines)):
            if frag in comp.lines[i].lower():
                return i
        if gcs is not None:
            gcs.pump(0.05)
        else:
            time.sleep(0.05)
    return -1


def _boots(tlog_path: Path) -> list[dict[str, list[float]]]:
    """Per autopilot boot (time_boot_ms going back), the boot times of each message name from
    the autopilot in the companion's tlog (a message without its own time gets the last)."""
    from mavlink_io.tlog import read_tlog

    boots: list[dict[str, list[float]]] = [{}]
    last = None
    with open(tlog_path, "rb") as f:
        for _t, p in read_tlog(f):
            if p.bad or (p.src_system, p.src_component) != (1, 1):
                continue
            tb = getattr(p._py, "time_boot_ms", None)
            if tb is not None:
                if last is not None and tb + 1000 < last:
                    boots.append({})
                last = tb
            if last is not None:
                boots[-1].setdefault(p.name, []).append(last / 1000.0)
    return boots


def _rate(times: list[float], t_from: float, t_to: float) -> float:
    ts = [t for t in times if t_from <= t <= t_to]
    return (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 2 and ts[-1] > ts[0] else 0.0


@dataclass
class Watched:
    lines: list[str]
    lost: int
    regained: int
    reboot_line: int
    summary: dict
    tlog: Path
    cycles: list[dict]
    reboots_seen_by_gcs: int
    run_after_reboot: object = None  # sim.sitl_driver.RunOutcome of the taxi run after it
    no_ekf_after_reboot: str | None = None  # why there was no such run (SitlTimeout's words)


@pytest.fixture(scope="module")
def watched(sitl_session_factory_module, tmp_path_factory):
    s = sitl_session_factory_module("rover")
    g = s.gcs
    out = tmp_path_factory.mktemp("link")
    scen = bench_scenarios(60, 5000, 4.0)[2]  # nominal: only a taxi run to forecast is needed
    pose = g.pose
    from sim.sitl_driver import TaxiRun, drive, runway_for_start, start_driving
    from sim.sitl_sticks import STICKS

    rw = runway_for_start((pose.lat_deg, pose.lon_deg), pose.yaw_rad, scen, RUN_UP_M["rover"])
    cfg = write_monitor_config(out / "m.yaml", rw, "rover", scen, speedup=s.speedup)
    tlog = out / "run.tlog"
    comp = Companion(
        companion_command(s.port, cfg, s.speedup, out, args=("--record", str(tlog))), out
    )
    try:
        assert _wait_line(comp, "AUTOPILOT: system 1", 0, 120, g) >= 0, comp.text()[-2000:]
        g.run_for(15)  # its stream requests take effect
        # 1. the autopilot goes silent (frozen), then comes back
        n = len(comp.lines)
        s.sitl.signal(signal.SIGSTOP)
        try:
            lost = _wait_line(comp, "heartbeat lost", n, 60)
        finally:
            s.sitl.signal(signal.SIGCONT)
        regained = _wait_line(comp, "regained", n, 60, g)
        g.run_for(10)
        # 2. ArduPilot reboots: a new clock, its stream rates back to its defaults
        n = len(comp.lines)
        g.command(REBOOT, (1.0,), sim_s=2.0, attempts=1)
        g.wait_reboot(before=0, rates_hz=GCS_RATES_HZ)
        reboot_line = _wait_line(comp, "reboot", n, 30, g)
        # 3. a short taxi run after the reboot, for the monitor to forecast, once this boot's
        # EKF uses GPS. Twice on 2026-12-22 (of nine runs) ArduRover's rebooted EKF did not
        # say so within 150 simulated s: then there is no run to forecast, and the test that
        # needs one skips with what the ground station heard (the others still assert).
        run_out, no_ekf = None, None
        try:
            prepare_vehicle(g, "rover")
        except SitlTimeout as exc:
            no_ekf = str(exc)
        if no_ekf is None:
            run = TaxiRun(g, STICKS["rover"], scen, 5002, rw, max_s=30.0)
            start_driving(g, "rover")
            drive(g, run)
            run_out = run.out
    finally:
        summary = comp.stop()
    cycles = [json.loads(x) for x in (out / "cycles.jsonl").read_text().splitlines() if x]
    return Watched(
        comp.lines, lost, regained, reboot_line, summary, tlog, cycles, g.reboots, run_out, no_ekf
    )


def test_a_silent_autopilot_is_noticed_and_its_return_too(watched):
    assert watched.lost >= 0, "no 'heartbeat lost' while SITL was frozen"
    assert watched.regained > watched.lost, "no 'regained' after SITL resumed"
    assert watched.summary["stopped_by"] == "SIGTERM"  # the same process ran on throughout


def test_after_a_reboot_the_telemetry_comes_back_at_the_rates_asked_for(watched):
    boots = _boots(watched.tlog)
    assert len(boots) >= 2 and watched.reboots_seen_by_gcs >= 1
    after = boots[-1]
    t_end = max(after["ATTITUDE"])
    for name, hz in (("GLOBAL_POSITION_INT", 10.0), ("ATTITUDE", 10.0)):
        rate = _rate(after[name], t_end - 25.0, t_end)
        assert abs(rate - hz) <= 0.1 * hz, (name, rate)


def test_after_a_reboot_the_monitor_forecasts_the_next_taxi_run(watched):
    # The rover drives only after the reboot, so the cycles that see it moving are that run's
    # (the run's last seconds may already be past its end: any of them, not the last few).
    if watched.no_ekf_after_reboot is not None:
        pytest.skip(f"ArduRover's rebooted EKF never used GPS: {watched.no_ekf_after_reboot}")
    o = watched.run_after_reboot
    # The run must be a taxi run (the driver's 5 m/s). It once was not: the driver started
    # before the rebooted EKF used GPS (the previous boot's "is using GPS" satisfied the wait)
    # and ArduRover's speed loop drove 8-16 m/s in circles (tests/unit/test_sitl_gcs_reboot.py).
    assert o is not None and 3.5 <= o.mean_speed_mps <= 6.5, f"not a taxi run: {o}"
    moving = [c for c in watched.cycles if (c["fused"]["speed_mps"] or 0.0) > 1.0]
    assert moving, "the monitor never saw the rover move after the reboot"
    why = {c["decisions"].get("cte", {}).get("no_forecast") for c in moving}
    assert any("cte" in c["forecasts"] for c in moving), f"no forecasts after the reboot: {why}"


def test_the_reboot_itself_is_reported(watched):
    assert watched.reboot_line >= 0, "the companion said nothing about the reboot"
