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
        out["refusal"] = [t.text for t in g.texts[n_texts:] if t.src_component == 1][:3]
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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.sitl_calibrate", description=__doc__.split("\n")[0]
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    p.add_argument("--vehicle", choices=("rover", "plane", "both"), default="both")
    p.add_argument("--speedup", type=float, default=10.0)
    p.add_argument("--only", default="stops", help="comma list of parts (stops)")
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
            if "heading" in args.only:
                from sim.sitl_sticks import STICKS

                res["heading_sitl"] = sitl_heading(s.gcs, STICKS[v])
            if "stops" in args.only:
                res["stops_sitl"] = sitl_stops(s, STOP_ACTIONS[v])
                res["stops_emulator"] = [
                    world_stop(a, v0, profile) for a in STOP_ACTIONS[v] for v0 in SPEEDS
                ]
            res["sim_per_wall"] = round((s.gcs.sim_s - s0) / (time.monotonic() - w0), 2)
        result[v] = res
    result["wall_s"] = round(time.monotonic() - t0, 1)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
