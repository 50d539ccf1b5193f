"""The learned component in SITL: our perception-error model and the study's controller driving
the real ArduPilot vehicle.

    python -m sim.sitl_driver --conn tcp:127.0.0.1:5760 --vehicle rover --seed0 5000 \
        --scenarios 60 --index 4 --write-config run.yaml --wait-companion 120 --json
    companion --conn udp:14550 --config run.yaml      # meanwhile: the monitor watches the run

Per taxi run (:class:`TaxiRun`, stepped on every true pose a :class:`GroundStation` hears):

1. the true pose comes from SITL's SIMSTATE (the simulation, not the EKF) and is put in the
   runway frame of geometry/ (cte > 0 left, he > 0 nose left);
2. the perception-error model of sim/perception.py (the same code and parameters as the
   emulator and the dataset, one ``NoiseSource(seed, [0])``, advanced on the same 50 ms grid
   of simulated time, so a seed gives the same noise, lock-ons and heading bursts as
   ``TaxiWorld([scenario], seed=seed, indices=[0])``) corrupts it into the estimate;
3. at every control tick (1 s) the estimate is published to the companion as NAMED_VALUE_FLOAT
   ``ACT_CTE`` (m) and ``ACT_HE`` (deg), through ArduPilot's routing (serial0 -> serial1), and
   the study's steering law (sim/controller.py) turns it into a steering angle, rate-limited as
   in the world;
4. the angle becomes a turn-rate demand on the sticks (sim/sitl_sticks.py: rover ACRO, plane
   FBWA, RC override from system 255), the speed is held at 5 m/s.

The monitor's action is the autopilot's business: rover HOLD and a disarm stop the vehicle as
ArduPilot does (the driver's sticks no longer matter); Plane MANUAL hands the sticks to a
simulated pilot who, ``pilot_reaction_s`` after the mode change, steers on the TRUE pose with
the same law (the emulator's semantics; until then the learned command stays on the stick).

The run starts when the vehicle, after a straight run-up from rest, crosses the scenario's start
point (``along = start_along_m``, world time 0) and ends when it has covered the episode's taxi
distance (``TaxiWorld``'s rule, same jitter), or stopped, or after ``max_s``. Outcome: first
violations of the true cte/he, maxima, the action as seen on the vehicle's HEARTBEAT, where and
when it came to rest (:class:`RunOutcome`).
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from companion.scenario import Scenario
from geometry import Runway, wrap_angle
from sim.controller import steering_command_rad
from sim.errors import SimError
from sim.perception import NoiseSource, PerceptionModel
from sim.sitl_gcs import GroundStation, Pose, SitlTimeout
from sim.sitl_sticks import STICKS, SpeedLoop, SticksSpec
from sim.world import WorldConfig

CTE_THR_M = 5.0
HE_THR_DEG = 5.0
STOPPED_MPS = 0.1  # slower than this = at rest
NVF_CTE, NVF_HE = "ACT_CTE", "ACT_HE"


def runway_for_start(
    pose_lat_lon: tuple[float, float],
    heading_rad: float,
    scenario: Scenario,
    run_up_m: float,
    start_along_m: float = 200.0,
    template: Runway | None = None,
) -> Runway:
    """A runway on which a vehicle at rest at ``pose`` pointing ``heading_rad``, after a straight
    run-up of ``run_up_m``, is at (``start_along_m``, ``scenario.start_cte_m``) with heading
    error ``scenario.start_he_rad``: lets one SITL instance serve run after run wherever the last
    one stopped. ``template`` gives name, size and elevation (default KMWH 04)."""
    from geometry import KMWH_04

    t = template or KMWH_04
    rw_heading = (heading_rad + scenario.start_he_rad) % (2 * math.pi)
    probe = Runway(
        t.name, pose_lat_lon[0], pose_lat_lon[1], rw_heading, t.length_m, t.width_m, t.elevation_m
    )
    # The run-up goes straight along heading_rad; in the probe frame its end is at:
    he = scenario.start_he_rad
    end_along, end_cte = run_up_m * math.cos(he), run_up_m * math.sin(he)
    # Put the threshold so that this end point is (start_along, start_cte).
    thr_lat, thr_lon = probe.from_runway(end_along - start_along_m, end_cte - scenario.start_cte_m)
    return Runway(
        t.name, float(thr_lat), float(thr_lon), rw_heading, t.length_m, t.width_m, t.elevation_m
    )


@dataclass
class RunOutcome:
    """One run through SITL. Times: simulated s from the run's start (world time 0)."""

    vehicle: str
    seed: int
    start_cte_m: float  # the true state when the run started (the scenario's, +- run-up error)
    start_he_deg: float
    scenario_start_cte_m: float
    scenario_start_he_deg: float
    period: str
    cloud: str
    duration_s: float = 0.0
    distance_m: float = 0.0
    first_cte_violation_s: float | None = None
    first_he_violation_s: float | None = None
    max_abs_cte_m: float = 0.0
    max_abs_he_deg: float = 0.0
    estimates: int = 0
    locks: int = 0
    bursts: int = 0
    action: str | None = None  # what the vehicle did: "hold", "manual", "disarm"
    action_s: float | None = None  # first HEARTBEAT showing it
    action_speed_mps: float | None = None
    action_cte_m: float | None = None
    pilot_s: float | None = None
    rest_s: float | None = None  # came to rest (< 0.1 m/s) after the action
    rest_cte_m: float | None = None
    stop_distance_m: float | None = None  # travelled from the action to rest
    stop_lateral_m: float | None = None  # |cte| change from the action to rest
    ended_by: str = ""
    mean_speed_mps: float = 0.0
    sim_per_wall: float = 0.0  # achieved SITL speed-up over the run
    # the driver's own timeliness: the longest gap (simulated s) between two of its steps once
    # the run started (0.05 s when it keeps up), and how many gaps exceeded 0.2 s. A starved
    # driver steers on stale poses, and the vehicle it drives is not the study's any more.
    max_step_gap_s: float = 0.0
    stalls: int = 0
    # intervals [start_s, end_s] of each requirement's true violation (end: the run's end if open)
    violations: dict = field(default_factory=lambda: {"cte": [], "he": []})
    # (t, along, cte, he_deg, speed, cte_est, he_est_deg, mode, steer_deg, ekf yaw - true yaw deg)
    trace: list = field(default_factory=list, repr=False)

    def to_dict(self, trace: bool = False) -> dict:
        d = asdict(self)
        if not trace:
            d.pop("trace")
        return d


class RunClock:
    """The clock of one run driven on SITL's poses (TaxiRun, sim/sitl_ads.py's AdsRun): world
    time 0 at ``t0_sim`` (simulated s), over ``linger_s`` after ``_ended_s``."""

    gcs: GroundStation
    t0_sim: float | None
    _ended_s: float | None
    linger_s: float

    @property
    def started(self) -> bool:
        return self.t0_sim is not None

    @property
    def t(self) -> float:
        """World time (s since the run started); negative during the run-up."""
        return -1.0 if self.t0_sim is None else self.gcs.sim_s - self.t0_sim

    @property
    def done(self) -> bool:
        return self._ended_s is not None and self.t >= self._ended_s + self.linger_s


def mark_interval(intervals: list, on: bool, t: float) -> None:
    """Extend the [start, end] intervals of a condition with its state at ``t`` (an open
    interval's end is None)."""
    if on and (not intervals or intervals[-1][1] is not None):
        intervals.append([round(t, 3), None])
    elif not on and intervals and intervals[-1][1] is None:
        intervals[-1][1] = round(t, 3)


def close_intervals(intervals: list, t: float) -> None:
    if intervals and intervals[-1][1] is None:
        intervals[-1][1] = round(t, 3)


def action_seen(gcs: GroundStation, sticks: SticksSpec) -> str | None:
    """What the vehicle's HEARTBEAT shows of a monitor's action: "disarm", "hold", "manual"
    (MANUAL when the vehicle drives in another mode), or None."""
    if gcs.armed is False:
        return "disarm"
    if sticks.hold_mode is not None and gcs.mode == sticks.hold_mode:
        return "hold"
    if gcs.mode == sticks.manual_mode and sticks.manual_mode != sticks.drive_mode:
        return "manual"
    return None


class TaxiRun(RunClock):
    """One taxi run of ``scenario`` / ``seed`` driven through ``gcs`` (module doc).

    ``runway``: the run's frame (see :func:`runway_for_start`). ``step(pose)`` is called for
    each true pose; :attr:`done` says when it is over. ``engage``: False drives the run-up only
    (calibration)."""

    def __init__(
        self,
        gcs: GroundStation,
        sticks: SticksSpec,
        scenario: Scenario,
        seed: int,
        runway: Runway,
        world: WorldConfig | None = None,
        speed_mps: float = 5.0,
        pilot_reaction_s: float = 1.0,
        max_s: float = 400.0,
        linger_s: float = 3.0,
        record_trace: bool = False,
    ) -> None:
        self.gcs = gcs
        self.sticks = sticks
        self.scenario = scenario
        self.seed = seed
        self.runway = runway
        self.cfg = cfg = world or WorldConfig()
        self.speed_mps = speed_mps
        self.pilot_reaction_s = pilot_reaction_s
        self.max_s = max_s
        self.linger_s = linger_s
        self.record_trace = record_trace
        noise = NoiseSource(seed, np.array([0]))
        self.perception = PerceptionModel(
            cfg.perception, np.array([int(scenario.period)]), np.array([int(scenario.cloud)]), noise
        )
        self.taxi_distance_m = cfg.taxi_distance_m * (
            1.0 + cfg.taxi_distance_jitter * (2.0 * float(noise.static_uniform[0, 0]) - 1.0)
        )
        self.speed_loop = SpeedLoop(sticks)
        self.t0_sim: float | None = None  # simulated time of world t = 0
        self.steps = 0  # perception advances since t0 (50 ms grid)
        self.steer_cmd = 0.0
        self.steer = 0.0
        self.cte_est = self.he_est = 0.0
        self.pilot = False
        self._pilot_at: float | None = None
        self._last_t: float | None = None
        self._drive_mode_seen = False
        self._ended_s: float | None = None
        self._wall0: float | None = None
        self._speed_sum = 0.0
        self._speed_n = 0
        self._prev_along: float | None = None
        self.along = self.cte = self.he = 0.0
        self.out = RunOutcome(
            sticks.vehicle,
            seed,
            math.nan,
            math.nan,
            scenario.start_cte_m,
            math.degrees(scenario.start_he_rad),
            scenario.period.name.lower(),
            scenario.cloud.name.lower(),
        )

    # -- the loop ---------------------------------------------------------------------------------
    def step(self, pose: Pose) -> None:
        import time

        if self._wall0 is None:
            self._wall0 = time.monotonic()
            self._sim0 = pose.t_s
        along, cte = self.runway.to_runway_scalar(pose.lat_deg, pose.lon_deg)
        he = float(wrap_angle(self.runway.heading_rad - pose.yaw_rad))
        self.along, self.cte, self.he = along, cte, he
        dt = 0.0 if self._last_t is None else max(0.0, pose.t_s - self._last_t)
        self._last_t = pose.t_s
        g = self.gcs
        if self.t0_sim is None:
            if along >= self.cfg.start_along_m:
                self._start(pose, cte, he)
            else:
                self._run_up(pose, he, dt)
                return
        t = self.t
        if self._ended_s is None and dt > 0:
            self.out.max_step_gap_s = round(max(self.out.max_step_gap_s, dt), 3)
            self.out.stalls += dt > 0.2
        self._advance_perception(t, cte)
        self._track(t, pose, along, cte, he)
        if self._ended_s is None and (
            along - self.cfg.start_along_m >= self.taxi_distance_m or t >= self.max_s
        ):
            self._end(t, "distance" if t < self.max_s else "max_s")
        if self._pilot_at is not None and t >= self._pilot_at:
            self.pilot, self._pilot_at = True, None
            self.out.pilot_s = round(t, 3)
        # steering: the learned command (held between ticks), or the pilot on the truth
        target = self.steer_cmd
        if self.pilot:
            target = float(steering_command_rad(self.cfg.controller, cte, he))
        step = math.radians(self.cfg.controller.max_steer_rate_deg_s) * dt
        self.steer += max(-step, min(step, target - self.steer))
        v = pose.speed_mps
        turn = v * math.tan(self.steer) / self.cfg.wheelbase_m
        manual = g.mode == self.sticks.manual_mode
        stick = self.sticks.manual_stick(turn, v) if manual else self.sticks.turn_stick(turn)
        target_v = self.speed_mps if self._ended_s is None else 0.0
        thr = self.speed_loop.throttle(target_v, v, dt)
        g.rc_override(self.sticks.channels(stick, thr))

    def _run_up(self, pose: Pose, he: float, dt: float) -> None:
        """From rest to speed, straight, holding the run's start heading (true yaw)."""
        err = float(wrap_angle(self.scenario.start_he_rad - he))  # > 0: turn left
        turn = max(-0.2, min(0.2, 1.5 * err))
        v = pose.speed_mps
        thr = self.speed_loop.throttle(self.speed_mps, v, dt)
        self.gcs.rc_override(self.sticks.channels(self.sticks.turn_stick(turn), thr))

    def _start(self, pose: Pose, cte: float, he: float) -> None:
        self.t0_sim = pose.t_s
        self.out.start_cte_m = round(cte, 3)
        self.out.start_he_deg = round(math.degrees(he), 3)
        self.perception.advance(self.cfg.dt_s, np.array([cte]), np.array([True]))  # stationary
        self._tick(0.0, cte, he)

    def _advance_perception(self, t: float, cte: float) -> None:
        # One advance per 50 ms of simulated time, exactly as TaxiWorld.step (the noise draws
        # and the lock/burst hazards are per step); a control tick every steps_per_control.
        dt = self.cfg.dt_s
        spc = self.cfg.steps_per_control
        active = np.array([self._ended_s is None])
        while (self.steps + 1) * dt <= t + 1e-9:
            self.steps += 1
            self.perception.advance(dt, np.array([cte]), active)
            if self.steps % spc == 0 and self._ended_s is None:
                self._tick(self.steps * dt, cte, self.he)

    def _tick(self, t: float, cte: float, he: float) -> None:
        from mavlink_io import messages as m

        est_c, est_h = self.perception.estimate(np.array([cte]), np.array([he]))
        self.cte_est, self.he_est = float(est_c[0]), float(est_h[0])
        self.steer_cmd = float(steering_command_rad(self.cfg.controller, est_c, est_h)[0])
        boot_ms = int(round(self.gcs.sim_s * 1000)) & 0xFFFFFFFF
        self.gcs.send(m.NamedValueFloat(boot_ms, NVF_CTE, self.cte_est))
        self.gcs.send(m.NamedValueFloat(boot_ms, NVF_HE, math.degrees(self.he_est)))
        self.out.estimates += 1
        st = self.perception.state
        self.out.locks = int(st.lock_count[0])
        self.out.bursts = int(st.burst_count[0])

    def _track(self, t: float, pose: Pose, along: float, cte: float, he: float) -> None:
        o, g = self.out, self.gcs
        c, h = abs(cte), abs(math.degrees(he))
        if self._ended_s is None:
            o.max_abs_cte_m = max(o.max_abs_cte_m, c)
            o.max_abs_he_deg = max(o.max_abs_he_deg, h)
            if o.first_cte_violation_s is None and c >= CTE_THR_M:
                o.first_cte_violation_s = round(t, 3)
            if o.first_he_violation_s is None and h >= HE_THR_DEG:
                o.first_he_violation_s = round(t, 3)
            for req, on in (("cte", c >= CTE_THR_M), ("he", h >= HE_THR_DEG)):
                mark_interval(o.violations[req], on, t)
            self._speed_sum += pose.speed_mps
            self._speed_n += 1
        o.duration_s = round(t, 3)
        o.distance_m = round(along - self.cfg.start_along_m, 2)
        action = action_seen(g, self.sticks) if self._ended_s is None else None
        if action and o.action is None:
            o.action, o.action_s = action, round(t, 3)
            o.action_speed_mps = round(pose.speed_mps, 3)
            o.action_cte_m = round(cte, 3)
            self._action_along = along
            if action == "manual":
                self._pilot_at = t + self.pilot_reaction_s
        if o.action in ("hold", "disarm") and o.rest_s is None and pose.speed_mps < STOPPED_MPS:
            o.rest_s = round(t, 3)
            o.rest_cte_m = round(cte, 3)
            o.stop_distance_m = round(along - self._action_along, 2)
            o.stop_lateral_m = round(abs(cte) - abs(o.action_cte_m), 3)
            if self._ended_s is None:
                self._end(t, "stopped")
        if self.record_trace:
            o.trace.append(
                (
                    round(t, 3),
                    round(along, 2),
                    round(cte, 3),
                    round(math.degrees(he), 2),
                    round(pose.speed_mps, 3),
                    round(self.cte_est, 3),
                    round(math.degrees(self.he_est), 2),
                    g.mode,
                    round(math.degrees(self.steer), 2),
                    None
                    if g.ekf_yaw_rad is None
                    else round(
                        math.degrees(math.remainder(g.ekf_yaw_rad - pose.yaw_rad, 2 * math.pi)), 2
                    ),
                )
            )

    def _end(self, t: float, why: str) -> None:
        import time

        self._ended_s = t
        o = self.out
        o.ended_by = why
        for iv in o.violations.values():
            close_intervals(iv, t)
        o.mean_speed_mps = round(self._speed_sum / max(1, self._speed_n), 3)
        wall = time.monotonic() - self._wall0 if self._wall0 else 0.0
        o.sim_per_wall = round((self.gcs.sim_s - self._sim0) / wall, 2) if wall > 0 else 0.0


def drive(gcs: GroundStation, run: TaxiRun, wall_s: float = 900.0, on_step=None) -> RunOutcome:
    """Step ``run`` on every new true pose until it is done; returns its outcome."""
    import time

    last: list = [None]
    prev = gcs.on_pose

    def on_pose(p: Pose) -> None:
        last[0] = p

    gcs.on_pose = on_pose
    end = time.monotonic() + wall_s
    try:
        while not run.done:
            if time.monotonic() > end:
                raise SimError(f"SITL run did not finish within {wall_s:g} wall s (t={run.t:.1f})")
            gcs.pump(0.02)
            while gcs.pump(0.0):  # everything already waiting: steer on the newest pose
                pass
            if last[0] is not None:
                p, last[0] = last[0], None
                run.step(p)
                if on_step is not None:
                    on_step(run)
    finally:
        gcs.on_pose = prev
    return run.out


# -- CLI --------------------------------------------------------------------------------------
def main(argv: Sequence[str] | None = None) -> int:
    """`python -m sim.sitl_driver`: one taxi run against a running SITL (module doc)."""
    import argparse

    from sim.sitl_session import prepare_vehicle

    p = argparse.ArgumentParser(
        prog="python -m sim.sitl_driver", description=__doc__.split("\n")[0]
    )
    p.add_argument("--conn", required=True, help="SITL serial0, e.g. tcp:127.0.0.1:5760")
    p.add_argument("--vehicle", choices=sorted(STICKS), default="rover")
    p.add_argument("--seed0", type=int, default=5000, help="draw seed (bench.closed_loop --seed0)")
    p.add_argument("--scenarios", type=int, default=60, help="draw size (bench --scenarios)")
    p.add_argument("--index", type=int, default=0, help="scenario index in the draw")
    p.add_argument("--start-limit", type=float, default=4.0, help="start |cte|/|he| limit (m/deg)")
    p.add_argument("--run-up", type=float, default=12.0, metavar="M", help="run-up length, m")
    p.add_argument("--write-config", metavar="OUT.yaml", help="write the run's monitor config here")
    p.add_argument(
        "--wait-companion",
        type=float,
        default=0.0,
        metavar="S",
        help="before driving, wait up to S wall seconds for a companion's HEARTBEAT (start it "
        "with the written config meanwhile); 0: drive at once",
    )
    p.add_argument("--json", action="store_true", help="print the outcome as one JSON object")
    args = p.parse_args(argv)
    try:
        from sim.sitl_session import bench_scenarios

        draw = bench_scenarios(args.scenarios, args.seed0, args.start_limit or None)
        scenario = draw[args.index]
        with GroundStation(args.conn) as gcs:
            prepare_vehicle(gcs, args.vehicle)
            pose = gcs.pose
            rw = runway_for_start((pose.lat_deg, pose.lon_deg), pose.yaw_rad, scenario, args.run_up)
            if args.write_config:
                from sim.sitl_session import write_monitor_config

                write_monitor_config(args.write_config, rw, args.vehicle, scenario)
            if args.wait_companion > 0:
                wait_for_companion(gcs, args.wait_companion)
            run = TaxiRun(gcs, STICKS[args.vehicle], scenario, args.seed0 + args.index, rw)
            start_driving(gcs, args.vehicle)
            out = drive(gcs, run)
    except SimError as exc:
        sys.stderr.write(f"sim.sitl_driver: error: {exc}\n")
        return 2
    print(json.dumps(out.to_dict()) if args.json else out)
    return 0


def wait_for_companion(gcs: GroundStation, wall_s: float) -> None:
    """Before driving: until a companion's HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) reaches
    serial0 through ArduPilot's routing, at most ``wall_s`` wall seconds (SitlTimeout)."""
    print("waiting for the companion's HEARTBEAT on serial0 ...", flush=True)
    gcs.wait_until(
        lambda: any(v[0] == 18 for v in gcs.heartbeats.values()),
        wall_s=wall_s,
        what="a companion HEARTBEAT",
    )


def start_driving(gcs: GroundStation, vehicle: str, attempts: int = 3) -> None:
    """Arm (forced: SITL's pre-arm checks are not ours to pass) and enter the drive mode. Tried
    ``attempts`` times: right after a reboot ArduPilot has accepted both and then shown neither
    on its HEARTBEAT within 5 simulated s (once in the SITL tests, not reproduced alone)."""
    from mavlink_io.commands import MavResult

    s = STICKS[vehicle]
    for attempt in range(attempts):
        gcs.rc_override(s.channels(0.0, 0.0))
        result = gcs.set_mode(s.drive_mode)
        if result is MavResult.TIMEOUT and gcs.mode == s.drive_mode:
            # the HEARTBEAT shows the mode although no COMMAND_ACK reached serial0 (seen twice
            # in ~30 runs while the companion was talking on serial1): the vehicle is there
            gcs.missed_acks += 1
            result = MavResult.ACCEPTED
        if result is MavResult.ACCEPTED and not gcs.armed:
            result = gcs.arm(True)
        if result is not MavResult.ACCEPTED:
            raise SimError(
                f"{vehicle}: arming or drive mode {s.drive_mode} refused ({result.name})"
            )
        try:
            gcs.wait_until(
                lambda: gcs.armed and gcs.mode == s.drive_mode, sim_s=5, what="armed, drive mode"
            )
            return
        except SitlTimeout:
            if attempt == attempts - 1:
                raise


if __name__ == "__main__":
    raise SystemExit(main())
