"""ArduPilot SITL against our emulator, measured side by side: how the vehicle stops, how fast
the autopilot answers, how its telemetry flows, how its heading and position respond.

    python -m bench.sitl_calibrate --json [--vehicle rover|plane|both] [--speedup 10]

Per vehicle, one SITL instance (sim/sitl_session.py) and, with the same manoeuvres, the emulator
(sim/world.py TaxiWorld stepped in process for the dynamics; sim/emulator.py over UDP for the
link). Measured:

- ``stops``: for each stop action (rover HOLD and disarm; plane disarm, and MANUAL with the
  pilot closing the throttle) from 3, 4, 5 and 6 m/s driving straight: time from the command to
  rest (< 0.1 m/s), distance travelled, and the fit of v(t) = v0 exp(-(t - dead)/tau) (dead
  time, time constant, their equivalent time ``distance / v0``, which the monitor's stopping
  model uses, companion/stopping.py);
- ``recovery`` (plane MANUAL): the pilot takes over 1 s after the command at |cte| 4 m heading
  3 deg toward the edge and steers back on the true pose: further lateral travel, time to turn;
- ``steering``: the turn-rate response to a 5 deg step of the study's steering angle (lag, gain);
- ``heading``: EKF yaw (ATTITUDE) and GPS course against SITL's true yaw, driving straight;
- ``telemetry`` / ``ack``: the rates and jitter of the streams the companion asks for, on its
  own link (serial1), and the COMMAND_ACK latency of DO_SET_MODE;
- ``table``: emulator vs SITL for each stop (time, distance: within 20 %?) and stream (rate:
  within 10 %?).

Re-run it against a newer ArduPilot (``$COMPANION_SITL_DIR``) and compare with docs/SITL.md.
Times are simulated seconds; SITL's clock is synthetic, so the machine's load does not change
them (``sim_per_wall`` says how fast it ran).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time

import numpy as np

SPEEDS = (3.0, 4.0, 5.0, 6.0)
STOP_ACTIONS = {"rover": ("hold", "disarm"), "plane": ("disarm", "disarm-forced", "manual")}
STOPPED_MPS = 0.1


# -- SITL manoeuvres ------------------------------------------------------------------------------
def _drive_straight(g, sticks, speed_mps: float, heading_rad: float, settle_s: float = 6.0):
    """Arm, drive mode, hold ``heading_rad`` (true yaw) at ``speed_mps`` until steady."""
    from sim.sitl_driver import start_driving
    from sim.sitl_sticks import SpeedLoop

    start_driving(g, sticks.vehicle)
    loop = SpeedLoop(sticks)
    last = [g.sim_s]
    steady_since = [None]

    def step() -> bool:
        p = g.pose
        dt = max(0.0, g.sim_s - last[0])
        last[0] = g.sim_s
        err = math.remainder(heading_rad - p.yaw_rad, 2 * math.pi)  # > 0: turn right (cw)
        turn_ccw = max(-0.3, min(0.3, -1.5 * err))
        g.rc_override(
            sticks.channels(sticks.turn_stick(turn_ccw), loop.throttle(speed_mps, p.speed_mps, dt))
        )
        if abs(p.speed_mps - speed_mps) < 0.05 and abs(err) < math.radians(0.5):
            steady_since[0] = steady_since[0] if steady_since[0] is not None else g.sim_s
        else:
            steady_since[0] = None
        return steady_since[0] is not None and g.sim_s - steady_since[0] >= settle_s

    g.wait_until(step, sim_s=90, what=f"steady at {speed_mps} m/s")
    return loop


def _fit_decay(ts: np.ndarray, vs: np.ndarray, v0: float) -> tuple[float, float]:
    """(dead_s, tau_s) of v = v0 exp(-(t - dead)/tau) fitted on 0.2 v0 <= v <= 0.9 v0."""
    sel = (vs >= 0.2 * v0) & (vs <= 0.9 * v0)
    if sel.sum() < 3:
        return math.nan, math.nan
    slope, icpt = np.polyfit(ts[sel], np.log(vs[sel] / v0), 1)
    tau = -1.0 / slope
    return float(icpt * tau), float(tau)


def _stop_metrics(samples: list[tuple[float, float, float, float]], v0: float) -> dict:
    """From (t since command, speed, east, north) samples to rest."""
    t = np.array([s[0] for s in samples])
    v = np.array([s[1] for s in samples])
    e = np.array([s[2] for s in samples])
    n = np.array([s[3] for s in samples])
    rest = np.flatnonzero(v < STOPPED_MPS)
    i = int(rest[0]) if rest.size else len(t) - 1
    dist = float(np.sum(np.hypot(np.diff(e[: i + 1]), np.diff(n[: i + 1]))))
    dead, tau = _fit_decay(t[: i + 1], v[: i + 1], v0)
    return {
        "v0_mps": round(v0, 3),
        "stop_time_s": round(float(t[i]), 2),
        "stop_distance_m": round(dist, 2),
        "equivalent_time_s": round(dist / v0, 3),
        "dead_time_s": round(dead, 3),
        "tau_s": round(tau, 3),
    }


def sitl_stop(g, sticks, action: str, v0: float, heading_rad: float) -> dict:
    """Drive at ``v0``, then the action; track the true position to rest."""
    from mavlink_io.commands import MavResult
    from sim.sitl_driver import STOPPED_MPS as _S  # noqa: F401 - same threshold

    _drive_straight(g, sticks, v0, heading_rad)
    p0 = g.pose
    v_start = p0.speed_mps
    t_cmd = g.sim_s
    n_acks = len(g.acks)
    if action == "hold":
        result = g.set_mode(sticks.hold_mode)
    elif action in ("disarm", "disarm-forced"):
        # the companion's command is unforced; forced (21196) overrides ArduPilot's checks
        result = g.arm(False, force=action == "disarm-forced")
    elif action == "manual":  # the pilot takes over and closes the throttle, rudder centred
        result = g.set_mode(sticks.manual_mode)
    else:
        raise ValueError(action)
    ack_sim_s = next((a[0] for a in g.acks[n_acks:]), math.nan) - t_cmd
    n_texts = len(g.texts)
    lat0 = math.radians(p0.lat_deg)
    samples = []

    refused = MavResult(result) is not MavResult.ACCEPTED

    def track() -> bool:
        p = g.pose
        if action == "manual" or refused:  # the pilot closes the throttle, rudder centred
            g.rc_override(sticks.channels(0.0, 0.0))
        e = math.radians(p.lon_deg - p0.lon_deg) * 6378137.0 * math.cos(lat0)
        nn = math.radians(p.lat_deg - p0.lat_deg) * 6378137.0
        samples.append((g.sim_s - t_cmd, p.speed_mps, e, nn))
        return p.speed_mps < STOPPED_MPS and g.sim_s - t_cmd > 1.0

    g.wait_until(track, sim_s=60, what=f"rest after {action}")
    out = _stop_metrics(samples, v_start)
    out.update(action=action, result=MavResult(result).name, ack_sim_s=round(ack_sim_s, 3))
    if refused:  # what the autopilot said, and the stop is the throttle closed instead
        out["refusal"] = [t.text for t in g.texts[n_texts:] if "arm" in t.text.lower()][:3]
    if not g.armed:
        g.arm(True)
    return out


def sitl_stops(session, actions, speeds=SPEEDS) -> list[dict]:
    from sim.sitl_sticks import STICKS

    g, sticks = session.gcs, STICKS[session.vehicle]
    heading = g.pose.yaw_rad
    out = []
    for action in actions:
        for v0 in speeds:
            out.append(sitl_stop(g, sticks, action, v0, heading))
            heading = (heading + math.pi) % (2 * math.pi)  # back and forth: stay near home
    return out


# -- the emulator's world ---------------------------------------------------------------------------
def world_stop(action: str, v0: float, profile: str) -> dict:
    """The same manoeuvre in TaxiWorld: straight at ``v0`` (estimator perfect), then the
    emulator's reaction to the action (sim/emulator.py ``_command``: a coast, sim/stops.py)."""
    from companion.scenario import CloudCover, PeriodOfDay, Scenario
    from sim.perception import PerceptionParams
    from sim.stops import coast_for
    from sim.world import TaxiWorld, WorldConfig

    cfg = WorldConfig(start_speed_mps=v0, perception=PerceptionParams(perfect=True))
    w = TaxiWorld([Scenario(PeriodOfDay.MORNING, CloudCover.NONE, 0.0, 0.0)], config=cfg)
    w.accel_cmd_mps2[:] = 0.0
    w.begin_stop(0, coast_for(profile, action.replace("-forced", "")))
    samples = []
    t0 = w.t_s
    a0, c0 = float(w.along_m[0]), float(w.cte_m[0])
    while float(w.speed_mps[0]) >= STOPPED_MPS and w.t_s - t0 <= 60:
        w.step()
        samples.append(
            (w.t_s - t0, float(w.speed_mps[0]), float(w.along_m[0]) - a0, float(w.cte_m[0]) - c0)
        )
    out = _stop_metrics(samples, v0)
    out["action"] = action
    return out


HEADINGS_DEG = (53.7, 143.7, 233.7, 323.7)


def _hold_and_sample(g, sticks, loop, heading_rad: float, speed_mps: float, hold_s: float):
    """Hold ``heading_rad`` at ``speed_mps`` for ``hold_s``; (EKF yaw, GPI hdg, GPS course)
    minus the true yaw, deg, one list each."""
    d_yaw: list[float] = []
    d_hdg: list[float] = []
    d_cog: list[float] = []
    t_end, last = g.sim_s + hold_s, [g.sim_s]

    def sample() -> bool:
        p = g.pose
        dt = max(0.0, g.sim_s - last[0])
        last[0] = g.sim_s
        err = math.remainder(heading_rad - p.yaw_rad, 2 * math.pi)
        turn = max(-0.3, min(0.3, -1.5 * err))
        thr = loop.throttle(speed_mps, p.speed_mps, dt)
        g.rc_override(sticks.channels(sticks.turn_stick(turn), thr))
        for acc, v in ((d_yaw, g.ekf_yaw_rad), (d_hdg, g.gpi_hdg_rad), (d_cog, p.course_rad)):
            if v is not None:
                acc.append(math.degrees(math.remainder(v - p.yaw_rad, 2 * math.pi)))
        return g.sim_s >= t_end

    g.wait_until(sample, sim_s=hold_s + 5)
    return d_yaw, d_hdg, d_cog


def sitl_heading(g, sticks, speed_mps: float = 5.0, hold_s: float = 10.0) -> list[dict]:
    """Driving straight on four headings: EKF yaw (ATTITUDE), GLOBAL_POSITION_INT hdg and GPS
    course (velocity) minus SITL's true yaw, deg (mean and SD over ``hold_s``)."""
    out = []
    for hdg in HEADINGS_DEG:
        h = math.radians(hdg)
        loop = _drive_straight(g, sticks, speed_mps, h, settle_s=3.0)
        lists = _hold_and_sample(g, sticks, loop, h, speed_mps, hold_s)
        row = {"heading_deg": hdg, "boot_s": round(g.sim_s, 1)}
        for name, acc in zip(("ekf_yaw", "gpi_hdg", "gps_course"), lists, strict=True):
            row[f"{name}_minus_true_deg"] = round(statistics.mean(acc), 2)
            row[f"{name}_sd_deg"] = round(statistics.pstdev(acc), 2)
        out.append(row)
    return out


STEER_STEP_DEG = 5.0


def _step_response(samples: list[tuple[float, float]], target_dps: float) -> dict:
    """(t since the step, yaw rate deg/s) -> the response's 63 % rise time and steady gain."""
    t = np.array([x[0] for x in samples])
    r = np.array([x[1] for x in samples])
    steady = float(np.median(r[t >= t[-1] - 1.0]))
    rise = t[np.flatnonzero(r >= 0.63 * steady)]
    return {
        "commanded_dps": round(target_dps, 3),
        "steady_dps": round(steady, 3),
        "gain": round(steady / target_dps, 3),
        "rise_63_s": round(float(rise[0]), 3) if rise.size else None,
    }


def sitl_steering(g, sticks, speed_mps: float = 5.0, hold_s: float = 4.0) -> dict:
    """A step of the study's steering angle (5 deg left) driving straight at 5 m/s: the TRUE
    yaw rate against the bicycle's v tan(steer) / L, through the driver's sticks."""
    from sim.world import WorldConfig

    loop = _drive_straight(g, sticks, speed_mps, g.pose.yaw_rad, settle_s=3.0)
    L = WorldConfig().wheelbase_m
    t0, last, prev = g.sim_s, [g.sim_s], [g.pose]
    samples: list[tuple[float, float]] = []

    def step() -> bool:
        p = g.pose
        dt = max(0.0, g.sim_s - last[0])
        last[0] = g.sim_s
        turn = p.speed_mps * math.tan(math.radians(STEER_STEP_DEG)) / L
        g.rc_override(
            sticks.channels(sticks.turn_stick(turn), loop.throttle(speed_mps, p.speed_mps, dt))
        )
        if dt > 0 and p is not prev[0]:
            rate = -math.degrees(math.remainder(p.yaw_rad - prev[0].yaw_rad, 2 * math.pi)) / (
                p.t_s - prev[0].t_s or dt
            )
            samples.append((g.sim_s - t0, rate))
        prev[0] = p
        return g.sim_s - t0 >= hold_s

    g.wait_until(step, sim_s=hold_s + 5)
    target = math.degrees(speed_mps * math.tan(math.radians(STEER_STEP_DEG)) / L)
    return _step_response(samples, target)


def world_steering(speed_mps: float = 5.0, hold_s: float = 4.0) -> dict:
    """The same step in TaxiWorld (its steering rate limit, 15 deg/s, is the only lag)."""
    from companion.scenario import CloudCover, PeriodOfDay, Scenario
    from sim.perception import PerceptionParams
    from sim.world import TaxiWorld, WorldConfig

    cfg = WorldConfig(start_speed_mps=speed_mps, perception=PerceptionParams(perfect=True))
    w = TaxiWorld([Scenario(PeriodOfDay.MORNING, CloudCover.NONE, 0.0, 0.0)], config=cfg)
    samples, t0 = [], w.t_s
    while w.t_s - t0 < hold_s:
        w.steer_cmd_rad[:] = math.radians(STEER_STEP_DEG)
        he0 = float(w.he_rad[0])
        w.step()
        samples.append((w.t_s - t0, math.degrees(float(w.he_rad[0]) - he0) / cfg.dt_s))
    target = math.degrees(speed_mps * math.tan(math.radians(STEER_STEP_DEG)) / cfg.wheelbase_m)
    return _step_response(samples, target)


RECOVERY_START = (4.0, 3.0)  # |cte| m, heading toward the edge deg


def _recovery_metrics(samples, rate0: float) -> dict:
    """(t since command, lateral travel toward the edge, lateral rate) until it turns back."""
    turn = next((i for i, s in enumerate(samples) if s[2] <= 0.0 and s[0] > 0.2), len(samples) - 1)
    t, travel, _ = samples[turn]
    return {
        "turned_back_s": round(t, 2),
        "lateral_travel_m": round(travel, 3),
        "equivalent_time_s": round(travel / rate0, 3),
        "max_lateral_m": round(max(x[1] for x in samples), 3),
    }


def sitl_recovery(g, sticks, heading_rad: float, pilot_reaction_s: float = 1.0) -> dict:
    """Plane MANUAL: at 5 m/s heading 3 deg toward the edge of a runway placed so the
    vehicle is 4 m off its centreline; the pilot steers back on the true pose after 1 s."""
    from companion.scenario import CloudCover, PeriodOfDay, Scenario
    from geometry import wrap_angle
    from sim.controller import ControllerParams, steering_command_rad
    from sim.sitl_driver import runway_for_start
    from sim.world import WorldConfig

    cte0, he0 = RECOVERY_START
    loop = _drive_straight(g, sticks, 5.0, heading_rad)
    p0 = g.pose
    sc = Scenario(PeriodOfDay.MORNING, CloudCover.NONE, cte0, math.radians(he0))
    rw = runway_for_start((p0.lat_deg, p0.lon_deg), p0.yaw_rad, sc, 0.0)
    g.set_mode(sticks.manual_mode)
    t0, last = g.sim_s, [g.sim_s]
    ctl, wcfg = ControllerParams(), WorldConfig()
    steer = [0.0]
    samples = []

    def step() -> bool:
        p = g.pose
        dt = max(0.0, g.sim_s - last[0])
        last[0] = g.sim_s
        _a, cte = rw.to_runway_scalar(p.lat_deg, p.lon_deg)
        he = float(wrap_angle(rw.heading_rad - p.yaw_rad))
        target = (
            float(steering_command_rad(ctl, cte, he)) if g.sim_s - t0 >= pilot_reaction_s else 0.0
        )
        step_max = math.radians(ctl.max_steer_rate_deg_s) * dt
        steer[0] += max(-step_max, min(step_max, target - steer[0]))
        turn = p.speed_mps * math.tan(steer[0]) / wcfg.wheelbase_m
        thr = loop.throttle(5.0, p.speed_mps, dt)
        g.rc_override(sticks.channels(sticks.manual_stick(turn, p.speed_mps), thr))
        rate = p.speed_mps * math.sin(he)
        samples.append((g.sim_s - t0, cte - cte0, rate))
        return g.sim_s - t0 > 1.0 and rate <= 0.0

    g.wait_until(step, sim_s=30, what="pilot turns back")
    g.set_mode(sticks.drive_mode)
    return _recovery_metrics(samples, 5.0 * math.sin(math.radians(he0)))


def world_recovery(pilot_reaction_s: float = 1.0) -> dict:
    """The same in TaxiWorld: the emulator's pilot (sim/world.py ``pilot``) after 1 s."""
    from companion.scenario import CloudCover, PeriodOfDay, Scenario
    from sim.perception import PerceptionParams
    from sim.world import TaxiWorld, WorldConfig

    cte0, he0 = RECOVERY_START
    cfg = WorldConfig(perception=PerceptionParams(perfect=True))
    sc = Scenario(PeriodOfDay.MORNING, CloudCover.NONE, cte0, math.radians(he0))
    w = TaxiWorld([sc], config=cfg)
    w.steer_cmd_rad[:] = 0.0  # the learned command holds the heading until the pilot acts
    samples, t0 = [], w.t_s
    while True:
        if w.t_s - t0 >= pilot_reaction_s:
            w.pilot[0] = True
        w.step()
        w.steer_cmd_rad[:] = 0.0
        rate = float(w.speed_mps[0] * math.sin(w.he_rad[0]))
        samples.append((w.t_s - t0, float(w.cte_m[0]) - cte0, rate))
        if (w.t_s - t0 > 1.0 and rate <= 0.0) or w.t_s - t0 > 30:
            break
    return _recovery_metrics(samples, 5.0 * math.sin(math.radians(he0)))


# -- the companion's link (serial1 / the emulator's link) --------------------------------------------
_NAMES = {33: "GLOBAL_POSITION_INT", 30: "ATTITUDE", 74: "VFR_HUD", 24: "GPS_RAW_INT", 2: "SYSTEM_TIME", 193: "EKF_STATUS_REPORT"}  # fmt: skip
_TIMED_NAMES = ("GLOBAL_POSITION_INT", "ATTITUDE", "SYSTEM_TIME")


def link_measure(port: int, sim_clock, speedup: float, listen_s: float = 30.0, modes=()) -> dict:
    """Be the companion on udpin ``port`` (system 1, component 191, its heartbeat): note the
    autopilot's default streams for 5 simulated s, ask for the companion's rates
    (mavlink_io.streams, as the live monitor does), measure each stream's rate and jitter
    over ``listen_s`` simulated s, then send DO_SET_MODE for each of ``modes`` (the mode it
    is already in, or the stop mode) and time each COMMAND_ACK. Simulated times: message
    times from time_boot_ms (a message without its own takes the last timed one's).
    ``sim_clock()`` pumps the other side when it runs in this thread (the emulator)."""
    from mavlink_io.commands import set_mode_command
    from mavlink_io.connection import MavlinkLink
    from mavlink_io.identity import HeartbeatSchedule
    from mavlink_io.messages import CommandAck
    from mavlink_io.streams import DEFAULT_RATES_HZ, StreamRequester

    link = MavlinkLink(f"udpin:127.0.0.1:{port}", 1, 191)
    hb = HeartbeatSchedule()
    req = StreamRequester(1, 1)
    boot = [None]
    seen: dict[str, list[float]] = {n: [] for n in _NAMES.values()}
    acks: list = []

    def pump(wall_s: float) -> None:
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            sim_clock()
            now = time.monotonic_ns()
            for m in hb.poll(int(now * speedup)):
                link.send(m)
            for p in link.recv(0.005):
                if p.bad or p.src_component != 1:
                    continue
                tb = getattr(p._py, "time_boot_ms", None)
                if tb is not None and p.name in _TIMED_NAMES:
                    boot[0] = tb / 1000.0
                if p.name in seen and boot[0] is not None:
                    seen[p.name].append(boot[0] if p.name not in _TIMED_NAMES else tb / 1000.0)
                msg = p.message()
                if isinstance(msg, CommandAck):
                    acks.append((time.monotonic(), boot[0], msg))
                    req.on_ack(msg, int(now * speedup))
                if req is not None:
                    req.on_message(p.msg_id, int(now * speedup))

    try:
        pump(5.0 / speedup)
        t_def = boot[0] or 0.0
        defaults = {n: _rate(ts, t_def - 4.0, t_def) for n, ts in seen.items()}
        t_req = time.monotonic()
        while time.monotonic() - t_req < (listen_s + 5.0) / speedup:
            for m in req.poll(int(time.monotonic_ns() * speedup)):
                link.send(m)
            pump(0.02)
        t1 = boot[0]
        out = {
            "default_hz": defaults,
            "requested_hz": {_NAMES[k]: v for k, v in DEFAULT_RATES_HZ.items()},
        }
        out["rates"] = {n: _stream_stats(ts, t1 - listen_s, t1) for n, ts in seen.items()}
        lat = []
        for mode in modes:
            n = len(acks)
            t_send, b_send = time.monotonic(), boot[0]
            link.send(set_mode_command(1, 1, mode))
            while len(acks) == n and time.monotonic() - t_send < 5.0:
                pump(0.005)
            if len(acks) > n:
                t_ack, b_ack, ack = acks[n]
                lat.append({"wall_ms": round((t_ack - t_send) * 1e3, 2), "sim_ms_wall_x_speedup": round((t_ack - t_send) * 1e3 * speedup, 1), "boot_ms_delta": round((b_ack - b_send) * 1e3, 1), "result": int(ack.result)})  # fmt: skip
        out["mode_ack"] = lat
        return out
    finally:
        link.close()


def _rate(ts: list[float], a: float, b: float) -> float:
    sel = [t for t in ts if a <= t <= b]
    return (
        round((len(sel) - 1) / (sel[-1] - sel[0]), 2) if len(sel) > 2 and sel[-1] > sel[0] else 0.0
    )


def _stream_stats(ts: list[float], a: float, b: float) -> dict:
    sel = [t for t in ts if a <= t <= b]
    gaps = np.diff(sel) if len(sel) > 2 else np.array([])
    return {
        "hz": _rate(ts, a, b),
        "gap_ms_mean": round(float(gaps.mean()) * 1e3, 1) if gaps.size else None,
        "gap_ms_sd": round(float(gaps.std()) * 1e3, 1) if gaps.size else None,
        "gap_ms_max": round(float(gaps.max()) * 1e3, 1) if gaps.size else None,
    }


def emulator_link(profile: str, speedup: float, modes) -> dict:
    """:func:`link_measure` against sim.emulator.Emulator (same streams, same requests),
    stepped in this thread so one process measures both sides."""
    from mavlink_io.profiles import AutopilotProfile
    from sim.emulator import Emulator, EmulatorConfig
    from sim.sitl_session import free_udp_port

    port = free_udp_port()
    emu = Emulator(f"udpout:127.0.0.1:{port}", EmulatorConfig(profile=AutopilotProfile(profile), seed=1, speedup=speedup, duration_s=400.0))  # fmt: skip
    wall0, t0 = time.monotonic(), emu.t_s

    def clock() -> None:
        while emu.t_s - t0 < (time.monotonic() - wall0) * speedup and not emu.finished:
            emu.step()

    try:
        return link_measure(port, clock, speedup, modes=modes)
    finally:
        emu.close()


def table(res: dict) -> list[dict]:
    """Emulator vs SITL, one row per quantity: the values side by side, their ratio and
    whether the emulator is within the goal (stops 20 %, stream rates 10 %)."""
    rows = []

    def add(what, sitl, emu, tol):
        ratio = None if not sitl else round(emu / sitl, 3)
        ok = None if ratio is None or tol is None else abs(ratio - 1.0) <= tol
        rows.append({"what": what, "sitl": sitl, "emulator": emu, "ratio": ratio, "within": ok})

    for a, b in zip(res.get("stops_sitl", []), res.get("stops_emulator", []), strict=False):
        key = f"{a['action']} from {b['v0_mps']:g} m/s"
        if a.get("result") not in (None, "ACCEPTED"):
            key += f" (SITL {a['result']}: the throttle closed instead)"
        add(f"stop time, {key} (s)", a["stop_time_s"], b["stop_time_s"], 0.20)
        add(f"stop distance, {key} (m)", a["stop_distance_m"], b["stop_distance_m"], 0.20)
    ls, le = res.get("link_sitl"), res.get("link_emulator")
    if ls and le:
        for name, st in ls["rates"].items():
            add(f"{name} rate as asked (Hz)", st["hz"], le["rates"][name]["hz"], 0.10)
            add(f"{name} gap SD (ms)", st["gap_ms_sd"], le["rates"][name]["gap_ms_sd"], None)
        for name, hz in ls["default_hz"].items():
            add(f"{name} rate before any request (Hz)", hz, le["default_hz"][name], None)
    ss, se = res.get("steering_sitl"), res.get("steering_emulator")
    if ss and se:
        add("turn rate / the bicycle's, 5 deg step", ss["gain"], se["gain"], 0.10)
        add("turn rate 63 % rise (s)", ss["rise_63_s"], se["rise_63_s"], None)
    rs, re_ = res.get("recovery_sitl"), res.get("recovery_emulator")
    if rs and re_:
        add(
            "pilot recovery: further lateral travel (m)",
            rs["lateral_travel_m"],
            re_["lateral_travel_m"],
            0.20,
        )
        add(
            "pilot recovery: time to turn back (s)", rs["turned_back_s"], re_["turned_back_s"], 0.20
        )
    for h in res.get("heading_sitl", []):
        add(
            f"EKF yaw - true yaw at {h['heading_deg']:g} deg, t={h['boot_s']:g} s (deg)",
            h["ekf_yaw_minus_true_deg"],
            0.0,
            None,
        )
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.sitl_calibrate", description=__doc__.split("\n")[0]
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    p.add_argument("--vehicle", choices=("rover", "plane", "both"), default="both")
    p.add_argument("--speedup", type=float, default=10.0)
    p.add_argument(
        "--only",
        default="link,steering,heading,recovery,stops",
        help="comma list of parts: link, steering, heading, recovery, stops (default: all)",
    )
    args = p.parse_args(argv)
    from sim.sitl import sitl_missing_reason
    from sim.sitl_session import SitlSession

    why = sitl_missing_reason()
    if why:
        sys.stderr.write(f"bench.sitl_calibrate: {why}\n")
        return 2
    vehicles = ("rover", "plane") if args.vehicle == "both" else (args.vehicle,)
    result: dict = {"bench": "sitl_calibrate", "speedup": args.speedup}
    t0 = time.monotonic()
    for v in vehicles:
        profile = "ardupilot-rover" if v == "rover" else "ardupilot-plane"
        res: dict = {}
        with SitlSession(v, speedup=args.speedup) as s:
            w0, s0 = time.monotonic(), s.gcs.sim_s
            if "recovery" in args.only and v == "plane":
                from sim.sitl_sticks import STICKS

                res["recovery_sitl"] = sitl_recovery(s.gcs, STICKS[v], s.gcs.pose.yaw_rad)
                res["recovery_emulator"] = world_recovery()
            if "steering" in args.only:
                from sim.sitl_sticks import STICKS

                res["steering_sitl"] = sitl_steering(s.gcs, STICKS[v])
                res["steering_emulator"] = world_steering()
            if "heading" in args.only:
                from sim.sitl_sticks import STICKS

                res["heading_sitl"] = sitl_heading(s.gcs, STICKS[v])
            if "link" in args.only:
                modes = (4, 4, 4) if v == "rover" else (0, 0, 0)  # the stop mode, thrice
                res["link_sitl"] = link_measure(
                    s.port, lambda: s.gcs.pump(0.0), args.speedup, modes=modes
                )
                res["link_emulator"] = emulator_link(profile, args.speedup, modes)
            if "stops" in args.only:
                res["stops_sitl"] = sitl_stops(s, STOP_ACTIONS[v])
                res["stops_emulator"] = [
                    world_stop(a, v0, profile) for a in STOP_ACTIONS[v] for v0 in SPEEDS
                ]
            res["sim_per_wall"] = round((s.gcs.sim_s - s0) / (time.monotonic() - w0), 2)
        res["table"] = table(res)
        result[v] = res
    result["wall_s"] = round(time.monotonic() - t0, 1)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
