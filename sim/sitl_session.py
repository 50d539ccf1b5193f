"""One SITL instance, its ground station, and the companion run against it, run after run.

    with SitlSession("rover", instance=3, speedup=10) as s:       # SITL up, EKF using GPS
        r = s.run(scenario, seed, monitor=True)                   # one taxi run (RunResult)
        r.outcome.first_cte_violation_s, r.summary["actions"], r.gcs_texts ...

``run`` places the run's runway where the vehicle stands (sim/sitl_driver.py
``runway_for_start``: one instance serves many runs, no 40 s EKF start-up each), writes the
monitor config for it, starts the companion exactly as a user would (``companion --conn
udp:PORT --config run.yaml --time-scale S``, a subprocess), waits until the ground station hears
the companion's HEARTBEAT through ArduPilot's routing, drives the run (the learned component:
sim/sitl_driver.py), stops the companion (SIGTERM: it writes its summary) and returns what the
vehicle did, what the companion decided and what the ground station saw.

Reusable pieces: :func:`prepare_vehicle` (rates on serial0, wait for the EKF, disarmed at rest),
:func:`write_monitor_config`, :func:`companion_command`, :class:`Companion`.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path

from companion.scenario import Scenario
from geometry import Centerline
from mavlink_io.connection import free_udp_port
from sim.errors import SimError
from sim.sitl import SitlConfig, SitlProcess
from sim.sitl_gcs import MSG_SIMSTATE, GroundStation, SitlTimeout
from sim.sitl_sticks import STICKS

# What the driver reads on serial0, Hz of simulated time, and no more (every message costs the
# driver CPU, and a starved driver steers on stale poses): SIMSTATE on the world's 50 ms grid,
# ATTITUDE at the same rate (its time_boot_ms is the clock), the EKF's velocity (speed) at
# 10 Hz, HEARTBEAT at 10 Hz (the mode change the companion commands seen within 0.1 s).
GCS_RATES_HZ = {MSG_SIMSTATE: 20.0, 30: 20.0, 33: 10.0, 0: 10.0}
RUN_UP_M = {"rover": 12.0, "plane": 14.0}  # straight run-up from rest to 5 m/s (measured)
PROFILE = {"rover": ("ardupilot-rover", "hold"), "plane": ("ardupilot-plane", "manual")}
EKF_READY = "is using GPS"


def bench_scenarios(n: int, seed0: int, start_limit: float | None = 4.0) -> list[Scenario]:
    """bench.closed_loop.scenarios_for, without importing bench (a higher room): scenario i of
    ``n`` runs on world seed ``seed0 + i``; with ``start_limit``, one LHS draw of ``n`` with
    start |cte| <= limit m and |he| <= limit deg, else the emulator's own draw per seed."""
    from sim.scenarios import ScenarioSpace, sample_scenarios

    if start_limit is None:
        return [sample_scenarios(1, seed0 + i)[0] for i in range(n)]
    lim = (-start_limit, start_limit)
    return sample_scenarios(n, seed0, ScenarioSpace(start_cte_m=lim, start_he_deg=lim))


def prepare_vehicle(gcs: GroundStation, vehicle: str, ekf_sim_s: float = 150.0) -> None:
    """Ask serial0 for the driver's streams and wait until the EKF uses GPS and a true pose
    is known, both in the autopilot's current boot (raises SitlTimeout otherwise). After a
    reboot the previous boot's "is using GPS" does not count: driven before its EKF has GPS,
    ArduRover's speed loop ran away (8-16 m/s in circles, tests/sitl/test_link_events.py)."""
    gcs.wait_until(lambda: gcs.vehicle_system is not None, wall_s=60, what="vehicle HEARTBEAT")
    gcs.set_rates(GCS_RATES_HZ)
    wall = max(60.0, ekf_sim_s)
    after = gcs.boot_sim_s if gcs.reboots else -1.0  # the first boot: any text of it
    gcs.wait_text(EKF_READY, sim_s=ekf_sim_s, wall_s=wall, after_s=after)
    gcs.wait_until(lambda: gcs.pose is not None, sim_s=5, what="SIMSTATE")


def write_monitor_config(
    path: str | Path,
    runway: Centerline,
    vehicle: str,
    scenario=None,
    action: str | None = None,
    speedup: float = 1.0,
    extra: dict | None = None,
    base=None,
) -> Path:
    """The companion's config for one run: ``base`` (a MonitorConfig; default the shipped
    defaults) with the run's path (a Runway, or a Track written inline), the vehicle's profile
    and action, the scenario's period of day (SITL's UTC is the wall clock) and, for an ADS
    scenario, its weather and intensity, and staleness timeouts of 2.5 s when the simulation
    runs faster than real time (the jitter of a sped-up link; 1 s at speed-up 1). ``extra``
    overrides sections (e.g. policy)."""
    import dataclasses

    import yaml

    from companion.config import default_config, to_dict
    from sim.ads.scenarios import AdsScenario

    d = to_dict(dataclasses.replace(base or default_config(), runway=runway))
    profile, default_action = PROFILE[vehicle]
    d["action"] = {"profile": profile, "action": action or default_action}
    if scenario is not None:
        d["scenario"]["period"] = scenario.period.name.lower()
        if isinstance(scenario, AdsScenario):
            d["scenario"]["weather"] = scenario.weather.name.lower()
            d["scenario"]["intensity_pct"] = float(scenario.intensity_pct)
    if speedup > 1.0:
        d["health"]["telemetry_timeout_s"] = 2.5
    merge_sections(d, extra)
    p = Path(path)
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    return p


def merge_sections(d: dict, extra: dict | None) -> dict:
    """monitor.yaml sections ``extra`` merged over the config dict ``d`` (in place, returned):
    each section's keys replace that section's (one level: a key whose value is a dict, e.g.
    ``requirements.cte``, is replaced whole); a section that is not a dict replaces it."""
    for section, values in (extra or {}).items():
        if isinstance(values, dict) and isinstance(d.get(section), dict):
            d[section].update(values)
        else:
            d[section] = values
    return d


def companion_command(
    port: int, config: Path, speedup: float, out: Path, no_action: bool = False, args=()
) -> list[str]:
    """The companion as a user starts it (the console script beside this Python)."""
    exe = Path(sys.executable).with_name("companion")
    head = [str(exe)] if exe.exists() else [sys.executable, "-m", "cli"]
    cmd = [*head, "--conn", f"udp:{port}", "--config", str(config)]
    cmd += ["--time-scale", f"{speedup:g}", "--log", str(out / "cycles.jsonl")]
    cmd += ["--summary-json", str(out / "summary.json"), "--quiet", *args]
    if no_action:
        cmd.append("--no-action")
    return cmd


class Companion:
    """The companion subprocess: started, its output kept, stopped with SIGTERM."""

    def __init__(self, cmd: list[str], out: Path) -> None:
        env = {**os.environ, "MAVLINK20": "1", "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
        self.out = out
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout_s: float = 20.0) -> dict:
        """SIGTERM, wait, and return its summary JSON ({} if it wrote none)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._reader.join(5)
        p = self.out / "summary.json"
        return json.loads(p.read_text()) if p.exists() else {}

    def text(self) -> str:
        return "".join(self.lines)


@dataclass
class RunResult:
    """One run: what the vehicle did (``outcome``), what the companion decided (``summary``,
    its JSON; ``cycles`` the cycle log path), what the ground station heard during the run."""

    outcome: object  # sim.sitl_driver.RunOutcome
    summary: dict
    monitor: bool
    config: Path
    cycles: Path | None
    companion_output: str
    gcs_texts: list = field(default_factory=list)  # Text from the companion (component 191..194)
    companion_heartbeat: tuple[int, int] | None = None  # (type, autopilot) heard on serial0
    companion_component: int | None = None
    t0_sim: float | None = None  # simulated time of the run's start (world t = 0)
    workdir: Path | None = None


class SitlSession:
    """One SITL instance and its ground station, reused by consecutive runs (module doc)."""

    def __init__(
        self,
        vehicle: str,
        instance: int | None = None,
        speedup: float = 10.0,
        port: int | None = None,
        workdir: str | Path | None = None,
        keep: bool = False,
    ) -> None:
        if vehicle not in STICKS:
            raise SimError(f"vehicle {vehicle!r}: expected one of {sorted(STICKS)}")
        self.vehicle = vehicle
        self.speedup = speedup
        self.port = port or free_udp_port()
        self.root = Path(workdir) if workdir else Path(tempfile.mkdtemp(prefix="sitl-session-"))
        self.root.mkdir(parents=True, exist_ok=True)
        self._own_root = workdir is None and not keep
        self._lease = None
        if instance is None:  # a free instance number, held until close()
            from sim.sitl import InstanceLease

            self._lease = InstanceLease()
            instance = self._lease.instance
        self.instance = instance
        self.sitl = SitlProcess(
            SitlConfig(vehicle, instance, speedup, self.port), workdir=self._dir("sitl")
        )
        self.gcs: GroundStation | None = None
        self.runs = 0

    def _dir(self, name: str) -> Path:
        p = self.root / name
        p.mkdir(parents=True, exist_ok=True)
        return p

    def start(self) -> SitlSession:
        self.sitl.start()
        try:
            self.gcs = GroundStation(self.sitl.gcs_conn)
            prepare_vehicle(self.gcs, self.vehicle)
        except (SimError, SitlTimeout) as exc:
            out = self.sitl.output()[-1500:]
            self.close()
            raise SimError(f"SITL {self.vehicle} did not come up: {exc}\n{out}") from exc
        return self

    def close(self) -> None:
        if self.gcs is not None:
            self.gcs.close()
            self.gcs = None
        self.sitl.stop()
        if self._lease is not None:
            self._lease.release()
            self._lease = None
        if self._own_root:
            shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> SitlSession:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # -- one run ------------------------------------------------------------------------------
    def run(
        self,
        scenario: Scenario,
        seed: int,
        monitor: bool = True,
        action_enabled: bool = True,
        action: str | None = None,
        config_extra: dict | None = None,
        companion_args: tuple[str, ...] = (),
        max_s: float = 400.0,
        record_trace: bool = False,
        record_tlog: bool = False,
        before_run=None,
        world=None,
        adaptation_from: Path | None = None,
    ) -> RunResult:
        """Drive one taxi run of ``scenario``/``seed``; with ``monitor`` the companion watches
        it (``action_enabled`` False: ``--no-action``, warnings only). ``world``: a
        sim.world.WorldConfig for the driver (e.g. perception failures off).
        ``adaptation_from``: an earlier run's adaptation state (its ``cycles.adaptation.json``),
        which this run's companion continues from, as a companion that stays up across taxi
        runs (or restarts beside its log) does."""
        from sim.sitl_driver import TaxiRun, runway_for_start

        out = self._begin_run()
        pose = self.gcs.pose
        runway = runway_for_start(
            (pose.lat_deg, pose.lon_deg), pose.yaw_rad, scenario, RUN_UP_M[self.vehicle]
        )
        cfg = write_monitor_config(
            out / "run.yaml", runway, self.vehicle, scenario, action, self.speedup, config_extra
        )
        run = TaxiRun(
            self.gcs,
            STICKS[self.vehicle],
            scenario,
            seed,
            runway,
            world=world,
            max_s=max_s,
            record_trace=record_trace,
        )
        if monitor and adaptation_from is not None and Path(adaptation_from).exists():
            shutil.copyfile(adaptation_from, out / "cycles.adaptation.json")
        return self._drive(
            out, cfg, run, monitor, action_enabled, companion_args, record_tlog, before_run, max_s
        )

    def run_ads(
        self,
        scenario,
        seed: int,
        monitor: bool = True,
        action_enabled: bool = True,
        config_extra: dict | None = None,
        companion_args: tuple[str, ...] = (),
        max_s: float = 150.0,
        record_trace: bool = False,
        record_tlog: bool = False,
    ) -> RunResult:
        """One lap of the lane-keeping ADS (sim/sitl_ads.py) in ``scenario`` (an
        sim.ads.scenarios.AdsScenario: weather and intensity; the start is the circuit's
        straight, placed where the rover stands), the companion on configs/ads.yaml's settings
        with that circuit (rover only: the ADS is a car)."""
        from companion.ads_config import ads_config
        from sim.sitl_ads import AdsRun, circuit_for_start

        if self.vehicle != "rover":
            raise SimError(f"the ADS is a car: run_ads needs the rover, not {self.vehicle!r}")
        out = self._begin_run()
        pose = self.gcs.pose
        track = circuit_for_start((pose.lat_deg, pose.lon_deg), pose.yaw_rad)
        cfg = write_monitor_config(
            out / "run.yaml",
            track,
            self.vehicle,
            scenario,
            None,
            self.speedup,
            config_extra,
            base=ads_config(),
        )
        run = AdsRun(
            self.gcs, STICKS[self.vehicle], scenario, seed, track, max_s=max_s,
            record_trace=record_trace,
        )  # fmt: skip
        return self._drive(
            out, cfg, run, monitor, action_enabled, companion_args, record_tlog, None, max_s
        )

    def _begin_run(self) -> Path:
        assert self.gcs is not None, "session not started"
        self.runs += 1
        out = self._dir(f"run{self.runs:03d}")
        self._settle()
        return out

    def _drive(
        self, out, cfg, run, monitor, action_enabled, companion_args, record_tlog, before_run,
        max_s,
    ) -> RunResult:  # fmt: skip
        """Start the companion (``monitor``), drive ``run`` (a TaxiRun or an AdsRun) to its
        end, stop the companion; what each side saw."""
        from sim.sitl_driver import drive, start_driving

        g = self.gcs
        comp = None
        n_texts = len(g.texts)
        hb_before = len(g.heartbeat_log)
        if monitor:
            args = (
                (*companion_args, "--record", str(out / "run.tlog"))
                if record_tlog
                else companion_args
            )
            cmd = companion_command(self.port, cfg, self.speedup, out, not action_enabled, args)
            comp = Companion(cmd, out)
            try:
                g.wait_until(
                    lambda: self._companion_key(hb_before) is not None or not comp.alive(),
                    wall_s=120,
                    what="companion HEARTBEAT on serial0",
                )
            except SitlTimeout:
                comp.stop()
                raise
            if not comp.alive():
                raise SimError(f"companion exited at start:\n{comp.text()[-2000:]}")
            if before_run is not None:
                before_run(self, comp)
        try:
            start_driving(g, self.vehicle)
            outcome = drive(g, run, wall_s=max(600.0, 3 * max_s / self.speedup + 120))
        finally:
            summary = comp.stop() if comp is not None else {}
        key = self._companion_key(hb_before)
        texts = [t for t in g.texts[n_texts:] if 191 <= t.src_component <= 194]
        return RunResult(
            outcome,
            summary,
            monitor,
            cfg,
            out / "cycles.jsonl" if monitor else None,
            comp.text() if comp is not None else "",
            texts,
            g.heartbeats.get(key) if key else None,
            key[1] if key else None,
            run.t0_sim,
            out,
        )

    def _companion_key(self, since: int) -> tuple[int, int] | None:
        """(system, component) of the first companion HEARTBEAT (type 18, component 191..194)
        logged after entry ``since`` of the ground station's heartbeat log."""
        for _t, sysid, comp, typ, _ap in self.gcs.heartbeat_log[since:]:
            if typ == 18 and 191 <= comp <= 194:
                return (sysid, comp)
        return None

    def _settle(self) -> None:
        """Before a run: at rest with the sticks centred (the last run may still roll)."""
        g = self.gcs
        s = STICKS[self.vehicle]
        centred = s.channels(0.0, 0.0)
        g.rc_override(centred)
        if s.hold_mode is not None and g.mode != s.hold_mode:
            g.set_mode(s.hold_mode)

        def at_rest() -> bool:
            g.rc_override(centred)  # an override lapses after 3 s (RC_OVERRIDE_TIME)
            return g.pose is not None and g.pose.speed_mps < 0.05

        g.wait_until(at_rest, sim_s=90, what="at rest")
