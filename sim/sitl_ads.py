"""The lane-keeping ADS in SITL: real ArduRover driving the lake circuit on our Dave-2-like
steering estimator (the study's second case study, outside our own world).

    with SitlSession("rover", speedup=5) as s:
        r = s.run_ads(AdsScenario(Weather.FOG, 90.0), seed=6)   # RunResult, outcome AdsOutcome

Per run (:class:`AdsRun`, stepped on every true pose the ground station hears, as
sim/sitl_driver.py's TaxiRun):

1. the circuit is put where the rover stands (:func:`circuit_for_start`: geometry.LAKE_CIRCUIT
   rotated and moved so that the rover, at rest, is at the start of its 205 m straight pointing
   along it; one SITL instance serves run after run wherever the last one stopped);
2. a straight run-up from rest to the cruise speed (10 m/s, the ADS world's), then the run
   (world time 0) from ``RUN_UP_M`` along the lap;
3. the true pose from SITL's SIMSTATE is projected on the circuit (continuous cursor: cte > 0
   left, he > 0 nose left, the road's curvature there); every 0.1 s the steering estimator of
   sim/ads/steering.py (the same code and parameters as the ADS world and its dataset, one car
   of ``(seed, index 0)``) turns it into ``sa_est``, which goes to the companion as
   NAMED_VALUE_FLOAT ``ADS_SA`` (deg, > 0 left) through ArduPilot's routing, and the car
   steers to it (rate-limited as in the world) as a turn-rate demand on the sticks (rover ACRO,
   sim/sitl_sticks.py: ``r = v tan(steer) / L``, the world's bicycle);
4. the monitor's HOLD is ArduRover's business: throttle off, the car coasts to rest.

The run ends when the car has covered the rest of the lap, or departed (completely off the road:
|cte| > width / 2 + the car's half width, where the Udacity simulator and the ADS world reset
it; SITL has no reset, so the run ends there), or came to rest after the action, or at
``max_s``. Outcome (:class:`AdsOutcome`): first violation (|cte| >= 5 m) and departure, the
action as seen on the vehicle's HEARTBEAT, where the car came to rest.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from companion.ads_config import STEER_NAME
from geometry import LAKE_CIRCUIT, Track
from geometry.enu import EnuFrame
from sim.ads.scenarios import AdsScenario
from sim.ads.steering import SteeringEstimator
from sim.ads.world import AdsConfig
from sim.errors import SimError
from sim.sitl_driver import RunClock, action_seen, close_intervals, mark_interval
from sim.sitl_gcs import GroundStation, Pose
from sim.sitl_sticks import SpeedLoop, SticksSpec

CTE_THR_M = 5.0
STOPPED_MPS = 0.1
# From rest to 10 m/s in ArduRover ACRO (ATC_ACCEL_MAX 1 m/s/s: ~50 m), and a margin to settle.
RUN_UP_M = 60.0


def circuit_for_start(
    pose_lat_lon: tuple[float, float],
    heading_rad: float,
    template: Track = LAKE_CIRCUIT,
    anchor_along_m: float = 0.0,
    straight_m: float = RUN_UP_M,
) -> Track:
    """``template`` rotated and moved (rigidly, in a local ENU plane) so that its centerline
    point at ``anchor_along_m`` is at ``pose`` and its tangent there points along
    ``heading_rad``. The road from the anchor must be straight for ``straight_m`` (the run-up);
    SimError otherwise."""
    s = np.linspace(anchor_along_m, anchor_along_m + straight_m, 50)
    if np.any(np.abs(template.curvature_at(s)) > 1e-9):
        raise SimError(
            f"track {template.name!r} is not straight for {straight_m:g} m from "
            f"{anchor_along_m:g} m: the run-up needs a straight"
        )
    lat = np.array([w[0] for w in template.waypoints])
    lon = np.array([w[1] for w in template.waypoints])
    e, n = template.frame.to_enu(lat, lon)
    ae, an = template.enu_at(anchor_along_m, 0.0)
    d = heading_rad - float(template.heading_at(anchor_along_m))  # clockwise from north
    c, sn = math.cos(d), math.sin(d)
    de, dn = e - float(ae), n - float(an)
    e2, n2 = de * c + dn * sn, -de * sn + dn * c
    here = EnuFrame(pose_lat_lon[0], pose_lat_lon[1], template.elevation_m)
    lat2, lon2 = here.from_enu(e2, n2)
    return Track(
        template.name,
        list(zip(map(float, lat2), map(float, lon2), strict=True)),
        width_m=template.width_m,
        closed=template.closed,
        turn_radius_m=template.turn_radius_m,
        elevation_m=template.elevation_m,
        max_chord_deg=template.max_chord_deg,
        reacquire_m=template.reacquire_m,
    )


@dataclass
class AdsOutcome:
    """One ADS run through SITL. Times: simulated s from the run's start (world time 0)."""

    vehicle: str
    seed: int
    weather: str
    intensity_pct: float
    duration_s: float = 0.0
    distance_m: float = 0.0
    first_cte_violation_s: float | None = None
    first_departure_s: float | None = None
    max_abs_cte_m: float = 0.0
    estimates: int = 0
    failures: dict = field(default_factory=dict)  # the estimator's failure onsets by kind
    action: str | None = None  # "hold" / "disarm" / "manual" as the vehicle's HEARTBEAT showed it
    action_s: float | None = None
    action_speed_mps: float | None = None
    action_cte_m: float | None = None
    rest_s: float | None = None
    rest_cte_m: float | None = None
    ended_by: str = ""
    mean_speed_mps: float = 0.0
    max_step_gap_s: float = 0.0  # as TaxiRun's: a starved driver is not the study's car
    stalls: int = 0
    violations: dict = field(default_factory=lambda: {"cte": []})
    # (t, along, cte, speed, sa_est deg, mode) per step, with record_trace
    trace: list = field(default_factory=list, repr=False)

    def to_dict(self, trace: bool = False) -> dict:
        d = asdict(self)
        if not trace:
            d.pop("trace")
        return d


class AdsRun(RunClock):
    """One ADS run of ``scenario`` / ``seed`` on ``track`` driven through ``gcs`` (module
    doc); the interface of sim.sitl_driver.TaxiRun (``step``, ``done``, ``t``, ``out``)."""

    def __init__(
        self,
        gcs: GroundStation,
        sticks: SticksSpec,
        scenario: AdsScenario,
        seed: int,
        track: Track,
        config: AdsConfig | None = None,
        run_up_m: float = RUN_UP_M,
        max_s: float = 150.0,
        linger_s: float = 3.0,
        record_trace: bool = False,
    ) -> None:
        self.gcs, self.sticks, self.scenario, self.seed = gcs, sticks, scenario, seed
        self.track = track
        self.cfg = cfg = config or AdsConfig()
        self.run_up_m = run_up_m
        self.max_s, self.linger_s, self.record_trace = max_s, linger_s, record_trace
        self.cursor = track.cursor()
        weather, intensity = np.array([int(scenario.weather)]), np.array([scenario.intensity_pct])
        self.estimator = SteeringEstimator(cfg.steering, weather, intensity, seed, np.array([0]))
        # The camera runs during the run-up too (a monitor that hears no estimator reports it
        # silent): its estimates then come from a second stream, (seed, index 1), so that the
        # run's own draws start at world time 0 as in the ADS world. They go out, but the
        # run-up steers on the road's heading.
        self.runup_estimator = SteeringEstimator(
            cfg.steering, weather, intensity, seed, np.array([1])
        )
        self._runup_next_s: float | None = None
        self.speed_loop = SpeedLoop(sticks)
        self.off_road_m = track.width_m / 2.0 + cfg.car_half_width_m
        self.lap_m = cfg.laps * track.length_m - run_up_m  # the rest of the lap after the run-up
        self.t0_sim: float | None = None
        self._p0: float | None = None  # cursor progress at the first pose
        self._last_t: float | None = None
        self._ended_s: float | None = None
        self._speed_sum, self._speed_n = 0.0, 0
        self.steer = self.sa_est = 0.0
        self.progress = self.cte = self.he = 0.0
        self.out = AdsOutcome(
            sticks.vehicle, seed, scenario.weather.name.lower(), scenario.intensity_pct
        )

    def step(self, pose: Pose) -> None:
        along, cte = self.cursor.project(pose.lat_deg, pose.lon_deg)
        he = self.cursor.heading_error(pose.yaw_rad)
        if self._p0 is None:
            self._p0 = self.cursor.progress_m
        self.progress = self.cursor.progress_m - self._p0
        self.cte, self.he = cte, he
        dt = 0.0 if self._last_t is None else max(0.0, pose.t_s - self._last_t)
        self._last_t = pose.t_s
        v = pose.speed_mps
        if self.t0_sim is None:
            if self.progress < self.run_up_m:
                if self._runup_next_s is None or pose.t_s >= self._runup_next_s - 1e-9:
                    self._runup_next_s = pose.t_s + self.cfg.estimator_period_s
                    self._publish(self.runup_estimator, cte, he, v)
                # hold the road's heading: he > 0 (nose left) -> turn right (< 0)
                turn = max(-0.2, min(0.2, -1.5 * he))
                thr = self.speed_loop.throttle(self.cfg.cruise_mps, v, dt)
                self.gcs.rc_override(self.sticks.channels(self.sticks.turn_stick(turn), thr))
                return
            self.t0_sim = pose.t_s
        t = self.t
        if self._ended_s is None and dt > 0:
            self.out.max_step_gap_s = round(max(self.out.max_step_gap_s, dt), 3)
            self.out.stalls += dt > 0.2
        period = self.cfg.estimator_period_s
        while self._ended_s is None and self.out.estimates * period <= t + 1e-9:
            self._estimate(cte, he, v)  # on the world's grid: t = 0, 0.1, 0.2, ... s
        self._track(t, pose, cte)
        if self._ended_s is None:
            if self.out.first_departure_s is not None:
                self._end(t, "departed")
            elif self.progress - self.run_up_m >= self.lap_m or t >= self.max_s:
                self._end(t, "lap" if t < self.max_s else "max_s")
        target = self.sa_est if self._ended_s is None else 0.0
        step = math.radians(self.cfg.max_steer_rate_deg_s) * dt
        self.steer += max(-step, min(step, target - self.steer))
        turn = v * math.tan(self.steer) / self.cfg.steering.wheelbase_m
        thr = self.speed_loop.throttle(self.cfg.cruise_mps if self._ended_s is None else 0.0, v, dt)
        self.gcs.rc_override(self.sticks.channels(self.sticks.turn_stick(turn), thr))

    def _publish(self, estimator: SteeringEstimator, cte: float, he: float, v: float) -> float:
        """One estimate (rad) of ``estimator`` from the true state, sent as ADS_SA (deg)."""
        from mavlink_io import messages as m

        curv = self.cursor.curvature_1pm
        est = estimator.estimate(
            self.cfg.estimator_period_s, np.array([cte]), np.array([he]), np.array([curv]),
            np.array([v]),
        )  # fmt: skip
        sa = float(est[0])
        boot_ms = int(round(self.gcs.sim_s * 1000)) & 0xFFFFFFFF
        self.gcs.send(m.NamedValueFloat(boot_ms, STEER_NAME, math.degrees(sa)))
        return sa

    def _estimate(self, cte: float, he: float, v: float) -> None:
        self.sa_est = self._publish(self.estimator, cte, he, v)
        self.out.estimates += 1
        e = self.estimator
        self.out.failures = {
            "lost": int(e.lost_count[0]),
            "ghost": int(e.ghost_count[0]),
            "spike": int(e.spike_count[0]),
        }

    def _track(self, t: float, pose: Pose, cte: float) -> None:
        o, g = self.out, self.gcs
        c = abs(cte)
        if self._ended_s is None:
            o.max_abs_cte_m = round(max(o.max_abs_cte_m, c), 3)
            if o.first_cte_violation_s is None and c >= CTE_THR_M:
                o.first_cte_violation_s = round(t, 3)
            if o.first_departure_s is None and c > self.off_road_m:
                o.first_departure_s = round(t, 3)
            mark_interval(o.violations["cte"], c >= CTE_THR_M, t)
            self._speed_sum += pose.speed_mps
            self._speed_n += 1
        o.duration_s = round(t, 3)
        o.distance_m = round(self.progress - self.run_up_m, 2)
        action = action_seen(g, self.sticks)
        if action and o.action is None and self._ended_s is None:
            o.action, o.action_s = action, round(t, 3)
            o.action_speed_mps = round(pose.speed_mps, 3)
            o.action_cte_m = round(cte, 3)
        if o.action and o.rest_s is None and pose.speed_mps < STOPPED_MPS:
            o.rest_s, o.rest_cte_m = round(t, 3), round(cte, 3)
            if self._ended_s is None:
                self._end(t, "stopped")
        if self.record_trace:
            o.trace.append(
                (round(t, 3), round(self.progress, 2), round(cte, 3), round(pose.speed_mps, 3),
                 round(math.degrees(self.sa_est), 2), g.mode)
            )  # fmt: skip

    def _end(self, t: float, why: str) -> None:
        self._ended_s = t
        self.out.ended_by = why
        close_intervals(self.out.violations["cte"], t)
        self.out.mean_speed_mps = round(self._speed_sum / max(1, self._speed_n), 3)


# -- CLI --------------------------------------------------------------------------------------
def main(argv=None) -> int:
    """`python -m sim.sitl_ads`: one ADS lap against a running ArduRover SITL (module doc)."""
    import argparse
    import json
    import sys

    from companion.scenario import Weather
    from sim.sitl_driver import drive, start_driving, wait_for_companion
    from sim.sitl_session import prepare_vehicle, write_monitor_config
    from sim.sitl_sticks import STICKS

    p = argparse.ArgumentParser(prog="python -m sim.sitl_ads", description=__doc__.split("\n")[0])
    p.add_argument("--conn", required=True, help="SITL serial0, e.g. tcp:127.0.0.1:5760")
    p.add_argument("--weather", choices=[w.name.lower() for w in Weather], default="fog")
    p.add_argument("--intensity", type=float, default=90.0, help="weather intensity, %% (90)")
    p.add_argument("--seed", type=int, default=6, help="the estimator's seed")
    p.add_argument("--max-s", type=float, default=150.0, help="longest run, simulated s")
    p.add_argument("--write-config", metavar="OUT.yaml", help="write the run's monitor config here")
    p.add_argument(
        "--wait-companion", type=float, default=0.0, metavar="S",
        help="before driving, wait up to S wall seconds for a companion's HEARTBEAT",
    )  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the outcome as one JSON object")
    args = p.parse_args(argv)
    if not 0.0 <= args.intensity <= 100.0:
        p.error(f"--intensity {args.intensity}: expected 0..100")
    w = Weather[args.weather.upper()]
    scenario = AdsScenario(w, 0.0 if w is Weather.CLEAR else args.intensity)
    try:
        from companion.ads_config import ads_config

        with GroundStation(args.conn) as gcs:
            prepare_vehicle(gcs, "rover")
            pose = gcs.pose
            track = circuit_for_start((pose.lat_deg, pose.lon_deg), pose.yaw_rad)
            if args.write_config:
                write_monitor_config(args.write_config, track, "rover", scenario, base=ads_config())
            if args.wait_companion > 0:
                wait_for_companion(gcs, args.wait_companion)
            run = AdsRun(gcs, STICKS["rover"], scenario, args.seed, track, max_s=args.max_s)
            start_driving(gcs, "rover")
            out = drive(gcs, run)
    except SimError as exc:
        sys.stderr.write(f"sim.sitl_ads: error: {exc}\n")
        return 2
    print(json.dumps(out.to_dict()) if args.json else out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
