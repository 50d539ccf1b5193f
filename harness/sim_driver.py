"""In-process closed loop: the taxiing world, the emulator's telemetry, the monitor core and the
action dispatcher, on simulated time, without sockets (for bench/closed_loop.py and tests).

The same path as live, minus the network: the world (``sim.world.TaxiWorld``, vehicle 0 of
``seed``, as ``sim.emulator`` builds it) -> the emulator's own message builder
(``sim.emulator_telemetry.TelemetryBuilder``, same rates) -> MAVLink 2 bytes (``mavlink_io``
Encoder) -> ``mavlink_io.decode.Decoder`` -> ``MonitorCore`` -> ``ActionDispatcher`` with a
``RecordingTransport`` whose callback plays the autopilot with the emulator's command semantics
(sim/emulator.py ``_command``): Rover HOLD and disarm coast to a stop as ArduPilot's vehicles do
(sim/stops.py); Plane MANUAL hands over
to a simulated pilot who steers on the TRUE position after ``pilot_reaction_s``; AUTO resumes.
COMMAND_ACKs come back one world step (50 ms) later. Time is the world's clock in int ns.

The lane-keeping ADS runs the same way with an ``sim.ads.scenarios.AdsScenario`` (the car on
the lake circuit, sim/ads/emulation.py): a run then ends at the car's first lane departure
(``first_departure_s``: completely off the road, sim.ads.emulation.off_road) as it ends when a
taxi run is done.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from companion.actions import ActionDispatcher, ActionOutcome, RecordingTransport
from companion.config import MonitorConfig
from companion.decisions import CycleResult, Requirement
from companion.scenario import Scenario
from models.api import Forecaster
from sim.stops import REFUSES_DISARM_ABOVE_MPS, coast_for

_CUSTOM_MODE_FLAG, _ARMED_FLAG = 1, 128
_MAV_STATE_ACTIVE, _MAV_STATE_STANDBY = 4, 3
_HE_THR_RAD = math.radians(5.0)


@dataclass(frozen=True)
class AlertRecord:
    t_s: float
    severity: int
    kind: str
    requirement: str | None
    text: str


@dataclass(frozen=True)
class ClosedLoopRun:
    """One simulated taxi run with the monitor in the loop. Times in simulated s from start."""

    seed: int
    scenario: Scenario
    profile: str
    action_enabled: bool
    duration_s: float
    first_cte_violation_s: float | None
    first_he_violation_s: float | None
    max_abs_cte_m: float
    max_abs_he_deg: float
    alerts: tuple[AlertRecord, ...]
    outcomes: tuple[ActionOutcome, ...]
    action_applied_s: float | None  # first command the simulated autopilot accepted
    stopped_s: float | None
    pilot_s: float | None
    cycles: int
    forecast_latency_ms: tuple[float, ...]
    # (start_s, end_s) of every violation of each requirement (true state, world steps)
    cte_violations: tuple[tuple[float, float], ...] = ()
    he_violations: tuple[tuple[float, float], ...] = ()
    first_departure_s: float | None = None  # ADS: the car left the track
    heading_bursts: int = 0  # the learned component's heading-error bursts (taxi world)

    def first_violation_s(self, req: Requirement) -> float | None:
        return self.first_cte_violation_s if req is Requirement.CTE else self.first_he_violation_s

    def warnings(self, req: Requirement | None = None) -> list[AlertRecord]:
        """Breach alerts (WARNING or CRITICAL predicted-violation/escalation) of ``req``."""
        return [
            a
            for a in self.alerts
            if a.kind in ("predicted_violation", "escalation")
            and (req is None or a.requirement == req.value)
        ]


class _Spans:
    """Violation intervals (start_s, end_s) per requirement from per-step flags."""

    def __init__(self) -> None:
        self.done: dict[str, list[tuple[float, float]]] = {"cte": [], "he": []}
        self.since: dict[str, float | None] = {"cte": None, "he": None}

    def step(self, t: float, cte: bool, he: bool) -> None:
        for name, on in (("cte", cte), ("he", he)):
            since = self.since[name]
            if on and since is None:
                self.since[name] = t
            elif not on and since is not None:
                self.done[name].append((since, t))
                self.since[name] = None

    def closed(self, name: str, t_end: float) -> tuple[tuple[float, float], ...]:
        since = self.since[name]
        tail = [(since, t_end)] if since is not None else []
        return tuple(self.done[name] + tail)


class _SimAutopilot:
    """The emulator's command semantics on a TaxiWorld (vehicle 0)."""

    def __init__(self, world, info, pilot_reaction_s: float) -> None:
        self.world = world
        self.info = info
        self.reaction_s = pilot_reaction_s
        self.custom_mode = info.mode("AUTO")
        self.armed = True
        self.pilot_at: float | None = None
        self.applied_s: float | None = None

    def __call__(self, cmd, t_ns: int):
        from mavlink_io.commands import ARM_FORCE_MAGIC, MavCmd, MavResult
        from mavlink_io.messages import CommandAck

        w, t = self.world, t_ns / 1e9
        result = MavResult.UNSUPPORTED
        if cmd.command == MavCmd.DO_SET_MODE and int(cmd.params[0]) & _CUSTOM_MODE_FLAG:
            mode = int(cmd.params[1])
            name = self.info.mode_name(mode)
            result = MavResult.FAILED if name.startswith("MODE(") else MavResult.ACCEPTED
            if result is MavResult.ACCEPTED and mode != self.custom_mode:
                self.custom_mode = mode
                if name == "HOLD":
                    w.begin_stop(0, coast_for(self.info.profile.value, "hold"))
                elif name == "MANUAL":
                    self.pilot_at = t + self.reaction_s
                elif name == "AUTO":
                    w.brake[0] = w.pilot[0] = False
        elif cmd.command == MavCmd.COMPONENT_ARM_DISARM:
            arm = cmd.params[0] >= 0.5
            limit = REFUSES_DISARM_ABOVE_MPS.get(self.info.profile.value)
            forced = cmd.params[1] == ARM_FORCE_MAGIC
            if not arm and not forced and limit is not None and float(w.speed_mps[0]) > limit:
                result = MavResult.FAILED  # ArduPlane thinks it is flying (sim/stops.py)
            else:
                if not arm and self.armed:
                    w.begin_stop(0, coast_for(self.info.profile.value, "disarm"))
                self.armed = arm
                result = MavResult.ACCEPTED
        if result is MavResult.ACCEPTED and self.applied_s is None:
            self.applied_s = t
        return CommandAck(int(cmd.command), int(result), 1, 191)


def run_closed_loop(
    seed: int,
    config: MonitorConfig,
    forecasters: Mapping[Requirement, Forecaster],
    action_enabled: bool = True,
    scenario: Scenario | None = None,
    duration_s: float | None = None,
    pilot_reaction_s: float = 1.0,
    linger_s: float = 3.0,
    max_s: float = 400.0,
    on_cycle=None,
    world_config=None,
    yaw_offset_deg: float = 0.0,
    setup_core=None,
) -> ClosedLoopRun:
    """Simulate one taxi run of ``seed`` with the monitor and ``config.action`` in the loop.

    ``on_cycle(result)`` sees every CycleResult (e.g. to record forecasts). A shifted test
    world (bench/shifted_worlds.py): ``world_config`` (sim.world.WorldConfig, e.g. another
    perception-error model), ``yaw_offset_deg`` (reported yaw minus the true track);
    ``setup_core(core)`` runs on the new MonitorCore before the first sample (e.g. to carry
    the adaptation state from the previous run)."""
    from companion.core import MonitorCore
    from mavlink_io import messages as m
    from mavlink_io.decode import Decoder
    from mavlink_io.profiles import profile_info
    from mavlink_io.wire import Encoder
    from sim.ads.emulation import make_world, off_road
    from sim.emulator_telemetry import DEFAULT_RATES_HZ, MEASURED_YAW_ERROR, TelemetryBuilder

    if scenario is None:
        from sim.scenarios import sample_scenarios  # scipy.stats: seconds to import

        scenario = sample_scenarios(1, seed)[0]
    world = make_world(scenario, seed, world_config)
    info = profile_info(config.action.profile)
    tel = TelemetryBuilder(
        world, config.mavlink.estimator, MEASURED_YAW_ERROR.get(info.profile.value), seed
    )
    tel.yaw_offset_rad = math.radians(yaw_offset_deg)
    enc = Encoder(1, 1)
    decoder = Decoder(config.mavlink.estimator)
    core = MonitorCore(config, forecasters)
    if setup_core is not None:
        setup_core(core)
    ap = _SimAutopilot(world, info, pilot_reaction_s)
    transport = RecordingTransport(ap)
    disp = ActionDispatcher(
        transport,
        config.action.profile,
        config.action.action,
        enabled=action_enabled,
        target=(1, 1),
        own_system=1,
    )
    intervals = {k: 1.0 / v for k, v in DEFAULT_RATES_HZ.items()}
    next_due = dict.fromkeys(intervals, 0.0)
    next_hb = 0.0
    alerts: list[AlertRecord] = []
    latencies: list[float] = []
    n_cycles = 0
    fc_v = fh_v = None
    max_c, max_h = abs(float(world.cte_m[0])), abs(float(world.he_rad[0]))
    stopped_s = pilot_s = ended_s = departed_s = None
    spans = _Spans()  # violation intervals of the true state

    def handle(r: CycleResult, t_ns: int) -> None:
        nonlocal n_cycles
        n_cycles += 1
        for a in r.alerts:
            alerts.append(
                AlertRecord(
                    t_ns / 1e9,
                    int(a.severity),
                    a.kind.value,
                    a.requirement.value if a.requirement else None,
                    a.text,
                )
            )
        for f in r.forecasts:
            latencies.append(f.latency_ns / 1e6)
        if on_cycle is not None:
            on_cycle(r)
        disp.handle(r, t_ns)

    while True:
        t = world.t_s
        if duration_s is not None and t >= duration_s:
            break
        if ended_s is not None and t >= ended_s + linger_s:
            break
        if t >= max_s:
            break
        if ap.pilot_at is not None and t >= ap.pilot_at:
            world.pilot[0] = True
            ap.pilot_at = None
            pilot_s = t
        world.step()
        tel.after_step()
        t = world.t_s
        t_ns = int(round(t * 1e9))
        c, h = abs(float(world.cte_m[0])), abs(float(world.he_rad[0]))
        max_c, max_h = max(max_c, c), max(max_h, h)
        if fc_v is None and c >= 5.0:
            fc_v = t
        if fh_v is None and h >= _HE_THR_RAD:
            fh_v = t
        spans.step(t, c >= 5.0, h >= _HE_THR_RAD)
        if stopped_s is None and bool(world.stopped[0]) and bool(world.brake[0]):
            stopped_s = t
        if departed_s is None and off_road(world):
            departed_s = t
        if ended_s is None and (
            bool(world.done[0]) or stopped_s is not None or departed_s is not None
        ):
            ended_s = t
        out: list = []
        if t >= next_hb:
            next_hb = t + 1.0
            base = _CUSTOM_MODE_FLAG | (_ARMED_FLAG if ap.armed else 0)
            status = _MAV_STATE_ACTIVE if ap.armed else _MAV_STATE_STANDBY
            out.append(m.Heartbeat(info.mav_type, info.autopilot, base, ap.custom_mode, status))
        for mid, iv in intervals.items():
            if t >= next_due[mid] - 1e-9:
                next_due[mid] = max(next_due[mid] + iv, t)
                out.append(tel.message(mid))
        if world.new_estimate[0]:
            out.extend(tel.estimator())
        raw = b"".join(enc.encode(msg) for msg in out)
        for s in decoder.decode_bytes(raw, t_ns):
            r = core.feed(s)
            if r is not None:
                handle(r, t_ns)
        r = core.poll(t_ns)
        if r is not None:
            handle(r, t_ns)
        transport.deliver_acks(disp, t_ns)
        disp.poll(t_ns)
    return ClosedLoopRun(
        seed=seed,
        scenario=scenario,
        profile=config.action.profile.value,
        action_enabled=action_enabled,
        duration_s=world.t_s,
        first_cte_violation_s=fc_v,
        first_he_violation_s=fh_v,
        max_abs_cte_m=max_c,
        max_abs_he_deg=math.degrees(max_h),
        alerts=tuple(alerts),
        outcomes=tuple(disp.outcomes),
        action_applied_s=ap.applied_s,
        stopped_s=stopped_s,
        pilot_s=pilot_s,
        cycles=n_cycles,
        forecast_latency_ms=tuple(latencies),
        cte_violations=spans.closed("cte", world.t_s),
        he_violations=spans.closed("he", world.t_s),
        first_departure_s=departed_s,
        heading_bursts=_burst_count(world),
    )


def _burst_count(world) -> int:
    """Heading-error bursts the taxi world's perception produced (the ADS world has none)."""
    perception = getattr(world, "perception", None)
    return 0 if perception is None else int(perception.state.burst_count[0])


def world_outcome(
    seed: int,
    scenario: Scenario,
    action: str | None,
    action_t_s: float | None,
    pilot_reaction_s: float = 1.0,
    linger_s: float = 3.0,
    max_s: float = 400.0,
    world_config=None,
    with_departure: bool = False,
    profile: str = "ardupilot-rover",
    on_step=None,
) -> tuple[float | None, float | None, float, float]:
    """The world alone with the autopilot's reaction to one accepted command at ``action_t_s``
    (simulated s, a control-cycle time), stepped exactly as :func:`run_closed_loop` steps it:
    ``action`` "hold"/"disarm" coasts to a stop from the next step as ``profile``'s vehicle
    does (sim/stops.py), "manual" hands over to the pilot ``pilot_reaction_s`` later; None: no
    action. Returns (first cte violation s, first he violation s, max |cte| m, duration s) and
    with ``with_departure`` the first departure s (ADS; None: none) too. Lets a policy sweep
    evaluate many alarm timings without re-running the monitor. ``world_config``: as
    :func:`run_closed_loop`'s. ``on_step(world)`` sees the world after every step (e.g. to
    fork it: bench/oracle_bound.py)."""
    from sim.ads.emulation import make_world, off_road

    world = make_world(scenario, seed, world_config)
    fc_v = fh_v = stopped_s = ended_s = pilot_at = departed_s = None
    max_c = abs(float(world.cte_m[0]))
    acted = action is None or action_t_s is None
    while True:
        t = world.t_s
        if (ended_s is not None and t >= ended_s + linger_s) or t >= max_s:
            break
        if pilot_at is not None and t >= pilot_at:
            world.pilot[0] = True
            pilot_at = None
        world.step()
        t = world.t_s
        c, h = abs(float(world.cte_m[0])), abs(float(world.he_rad[0]))
        max_c = max(max_c, c)
        if fc_v is None and c >= 5.0:
            fc_v = t
        if fh_v is None and h >= _HE_THR_RAD:
            fh_v = t
        if stopped_s is None and bool(world.stopped[0]) and bool(world.brake[0]):
            stopped_s = t
        if departed_s is None and off_road(world):
            departed_s = t
        if ended_s is None and (
            bool(world.done[0]) or stopped_s is not None or departed_s is not None
        ):
            ended_s = t
        if on_step is not None:
            on_step(world)
        if not acted and int(round(t * 1e9)) >= int(round(action_t_s * 1e9)):
            acted = True
            if action in ("hold", "disarm"):
                world.begin_stop(0, coast_for(profile, action))
            elif action == "manual":
                pilot_at = t + pilot_reaction_s
    if with_departure:
        return fc_v, fh_v, max_c, world.t_s, departed_s
    return fc_v, fh_v, max_c, world.t_s
