"""`companion demo`: the autopilot emulator and the live monitor together on UDP loopback.

The emulator runs as a separate process (``python -m sim.emulator --conn udpout:127.0.0.1:PORT``)
on a scenario whose learned estimator fails (default seed :data:`DEMO_SEED`: the estimator locks
onto a parallel line and the aircraft drifts out of the 5 m corridor ~44 s into the run), by
default as ArduPilot Rover with HOLD as the action (:data:`DEMO_PROFILE`). The
monitor is :class:`companion.app.LiveMonitor`, the same code as ``companion --conn``, with its
clock scaled by the emulator's speed-up.

Ground truth comes from the emulator's own record (its final JSON summary: first violation of
the TRUE cte/he, STATUSTEXT arrival times in simulated seconds, mode changes), and the
counterfactual "what would have happened without any action" from the same world simulated
offline with the same seed (``sim.world.TaxiWorld`` is deterministic): ``prevented`` is true
when the counterfactual violates and the real run, with the action, does not.
"""

from __future__ import annotations

import dataclasses
import json
import math
import socket
import subprocess
import sys
import threading
from dataclasses import dataclass, field

from companion.config import DEFAULT_ACTION, ActionConfig, AutopilotProfile, MonitorConfig
from companion.errors import CompanionError

DEMO_SEED = 53
DEMO_SPEEDUP = 2.5
# Rover HOLD brakes to a stop: on the default seed it keeps the aircraft inside the corridor.
# With Plane MANUAL the simulated pilot (1 s reaction) recovers, but only after |cte| touched
# 5.07 m; `--profile ardupilot-plane` shows that case.
DEMO_PROFILE = "ardupilot-rover"
EMULATOR_PROFILES = ("ardupilot-plane", "ardupilot-rover")
DEMO_STALE_S = 2.5
_AFTER_VIOLATION_S = 25.0  # simulated seconds kept after the counterfactual violation
_BOOT_OFFSET_S = 30.0  # sim.emulator_telemetry.BOOT_OFFSET_S: time_boot_ms at sim t = 0


@dataclass(frozen=True)
class DemoOptions:
    seed: int | None = None
    speedup: float | None = None
    action_enabled: bool = True
    profile: str | None = None
    port: int = 0
    plot: str | None = "demo.png"
    log: str | None = None
    duration_s: float | None = None
    test_forecaster: bool = False
    live_lines: bool = True
    pilot_reaction_s: float = 1.0
    emulator_args: tuple[str, ...] = ()  # extra `python -m sim.emulator` options (faults)


@dataclass(frozen=True)
class Counterfactual:
    """The run without any intervention, at the world's 20 Hz. cte m, he deg, t sim s."""

    first_cte_violation_s: float | None
    first_he_violation_s: float | None
    t_s: tuple[float, ...]
    cte_m: tuple[float, ...]
    he_deg: tuple[float, ...]


@dataclass
class DemoResult:
    scenario_seed: int
    profile: str
    speedup: float
    action_enabled: bool
    models: dict[str, str]
    emulator: dict
    counterfactual: Counterfactual
    monitor: dict
    cycles: list[tuple[float, float, float, float | None, float | None]] = field(repr=False)
    truth: list[tuple[float, float, float]] = field(repr=False)
    plot: str | None = None

    # -- derived ----------------------------------------------------------------------------------
    def _breach_texts(self, label: str | None) -> list[float]:
        return [
            t["t_s"]
            for t in self.emulator.get("statustexts", ())
            if t["severity"] <= 4
            and ("breach" in t["text"] or "CRIT" in t["text"])
            and (label is None or t["text"].startswith(label + " "))
        ]

    @property
    def violated_requirement(self) -> str | None:
        """ "CTE" or "HE": the first to be violated (actually, else in the counterfactual)."""
        e, c = self.emulator, self.counterfactual
        for cte, he in (
            (e.get("first_cte_violation_s"), e.get("first_he_violation_s")),
            (c.first_cte_violation_s, c.first_he_violation_s),
        ):
            if cte is not None or he is not None:
                return "CTE" if he is None or (cte is not None and cte <= he) else "HE"
        return None

    @property
    def first_warning_s(self) -> float | None:
        """Simulated time the emulator RECEIVED the first WARNING/CRITICAL breach text of the
        requirement that is violated (of any requirement when none is)."""
        ts = self._breach_texts(self.violated_requirement)
        return min(ts) if ts else None

    @property
    def first_any_warning_s(self) -> float | None:
        ts = self._breach_texts(None)
        return min(ts) if ts else None

    @property
    def first_violation_s(self) -> float | None:
        """First actual violation of the violated requirement (simulated s), None if none."""
        r = self.violated_requirement
        return None if r is None else self.emulator.get(f"first_{r.lower()}_violation_s")

    @property
    def counterfactual_violation_s(self) -> float | None:
        r = self.violated_requirement
        c = self.counterfactual
        if r is None:
            return None
        return c.first_cte_violation_s if r == "CTE" else c.first_he_violation_s

    @property
    def action_outcome(self) -> dict | None:
        acts = [a for a in self.monitor.get("actions", ()) if not a["suppressed"]]
        return acts[0] if acts else None

    @property
    def prevented(self) -> bool | None:
        """None when nothing would have gone wrong; else whether the action kept the vehicle
        inside both limits where the counterfactual breached them."""
        if self.counterfactual_violation_s is None:
            return None
        if not self.action_enabled or self.action_outcome is None:
            return False
        c, e = self.counterfactual, self.emulator
        for cf, real in (
            (c.first_cte_violation_s, e.get("first_cte_violation_s")),
            (c.first_he_violation_s, e.get("first_he_violation_s")),
        ):
            if cf is not None and real is not None:
                return False
        return True

    def to_json_dict(self) -> dict:
        w, v = self.first_warning_s, self.first_violation_s
        basis = v if v is not None else self.counterfactual_violation_s
        act = self.action_outcome
        return {
            "scenario_seed": self.scenario_seed,
            "profile": self.profile,
            "speedup": self.speedup,
            "models": self.models,
            "warnings": self.monitor.get("warnings", 0) + self.monitor.get("criticals", 0),
            "violated_requirement": self.violated_requirement,
            "first_warning_s": w,
            "first_any_warning_s": self.first_any_warning_s,
            "first_violation_s": v,
            "first_cte_violation_s": self.emulator.get("first_cte_violation_s"),
            "first_he_violation_s": self.emulator.get("first_he_violation_s"),
            "counterfactual_violation_s": self.counterfactual_violation_s,
            "lead_time_s": None if w is None or basis is None else round(basis - w, 3),
            "lead_time_basis": "actual" if v is not None else "counterfactual",
            "action": None if act is None else act["action"],
            "action_acked": None if act is None else act["result"] == "ACCEPTED",
            "action_enabled": self.action_enabled,
            "mode_changes": self.emulator.get("mode_changes"),
            "prevented": self.prevented,
            "max_abs_cte_m": self.emulator.get("max_abs_cte_m"),
            "max_abs_he_deg": self.emulator.get("max_abs_he_deg"),
            "stopped_s": self.emulator.get("stopped_s"),
            "pilot_took_over_s": self.emulator.get("pilot_took_over_s"),
            "cycles": self.monitor.get("cycles"),
            "bad_input": self.monitor.get("bad_input"),
            "plot": self.plot,
        }

    def summary_lines(self) -> list[str]:
        d = self.to_json_dict()

        def s(x):
            return "none" if x is None else f"{x:.1f} s"

        return [
            f"demo: seed {d['scenario_seed']}, {d['profile']}, x{d['speedup']:g}, models "
            + ", ".join(f"{k}={v}" for k, v in d["models"].items()),
            f"demo: {d['warnings']} warning(s); first warning received at {s(d['first_warning_s'])}; "
            f"first actual violation {s(d['first_violation_s'])} "
            f"(without action: {s(d['counterfactual_violation_s'])}); lead time "
            f"{s(d['lead_time_s'])} ({d['lead_time_basis']})",
            f"demo: action {d['action'] or 'none'}"
            + ("" if d["action_enabled"] else " (disabled: --no-action)")
            + (f", acknowledged: {d['action_acked']}" if d["action"] else "")
            + f"; max |cte| {d['max_abs_cte_m']:.2f} m; prevented: {d['prevented']}",
            f"demo: plot {d['plot']}" if d["plot"] else "demo: no plot",
        ]


def counterfactual(seed: int, max_s: float = 400.0) -> Counterfactual:
    """Simulate the emulator's world (same scenario, seed, vehicle index 0) with no action."""
    from sim.scenarios import sample_scenarios
    from sim.world import TaxiWorld

    w = TaxiWorld([sample_scenarios(1, seed)[0]], seed=seed, indices=[0])
    fc = fh = None
    ts, cs, hs = [0.0], [float(w.cte_m[0])], [math.degrees(float(w.he_rad[0]))]
    while not w.done[0] and w.t_s < max_s:
        w.step()
        c, h = float(w.cte_m[0]), math.degrees(float(w.he_rad[0]))
        if fc is None and abs(c) >= 5.0:
            fc = w.t_s
        if fh is None and abs(h) >= 5.0:
            fh = w.t_s
        ts.append(w.t_s)
        cs.append(c)
        hs.append(h)
    return Counterfactual(fc, fh, tuple(ts), tuple(cs), tuple(hs))


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _demo_config(cfg: MonitorConfig, profile: str) -> MonitorConfig:
    """The config the demo monitor runs: the emulator's profile with its default action."""
    p = AutopilotProfile(profile)
    if cfg.action.profile is not p:
        cfg = dataclasses.replace(cfg, action=ActionConfig(p, DEFAULT_ACTION[p]))
    # The estimator publishes at 1 Hz; the monitor's clock is the wall clock x speed-up, so a
    # few ms of scheduling jitter become tens of simulated ms. A staleness timeout of exactly
    # one estimator period would flap; allow DEMO_STALE_S (stated in the JSON output).
    h = cfg.health
    if h.estimator_timeout_s < DEMO_STALE_S or h.telemetry_timeout_s < DEMO_STALE_S:
        cfg = dataclasses.replace(
            cfg,
            health=dataclasses.replace(
                h,
                estimator_timeout_s=max(h.estimator_timeout_s, DEMO_STALE_S),
                telemetry_timeout_s=max(h.telemetry_timeout_s, DEMO_STALE_S),
            ),
        )
    return cfg


def run_demo(cfg: MonitorConfig, opts: DemoOptions) -> DemoResult:
    """Run the emulator and the monitor on loopback; see the module docstring."""
    from companion.app import LiveMonitor, LiveOptions, format_cycle, load_forecasters

    seed = DEMO_SEED if opts.seed is None else opts.seed
    speedup = DEMO_SPEEDUP if opts.speedup is None else opts.speedup
    if not speedup > 0:
        raise CompanionError(f"--speedup {speedup}: expected > 0")
    profile = opts.profile or DEMO_PROFILE
    cfg = _demo_config(cfg, profile)
    cf = counterfactual(seed)
    duration = opts.duration_s
    if duration is None:
        v = [t for t in (cf.first_cte_violation_s, cf.first_he_violation_s) if t is not None]
        duration = min(v) + _AFTER_VIOLATION_S if v and min(v) > 0 else 90.0
    forecasters, names = load_forecasters(cfg, opts.test_forecaster)
    port = opts.port or free_udp_port()
    cmd = [
        sys.executable,
        "-m",
        "sim.emulator",
        "--conn",
        f"udpout:127.0.0.1:{port}",
        "--seed",
        str(seed),
        "--speedup",
        str(speedup),
        "--profile",
        profile,
        "--duration",
        str(duration),
        "--pilot-reaction",
        str(opts.pilot_reaction_s),
        *opts.emulator_args,
    ]
    emu_lines: list[str] = []
    proc: list[subprocess.Popen] = []
    cycles: list = []
    truth: list = []
    offset = [None]  # sim time - driver time (s), from the latest position fix

    def start_emulator(t_ns, kind, detail):
        if kind == "start" and not proc:
            proc.append(
                subprocess.Popen(
                    cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1
                )
            )
            threading.Thread(
                target=_pump, args=(proc[0], emu_lines, opts.live_lines), daemon=True
            ).start()
        if opts.live_lines and kind != "start":
            print(f"monitor  {kind.upper()}: {detail}", flush=True)

    cursor = cfg.runway.cursor()

    def on_sample(s):
        if type(s).__name__ == "PositionFix":
            sim_t = s.time_boot_ms / 1000.0 - _BOOT_OFFSET_S
            offset[0] = sim_t - s.t_ns / 1e9
            along, cte = cursor.project(s.lat_deg, s.lon_deg)
            truth.append((sim_t, float(cte), float(along)))

    def on_cycle(r, now_ns):
        sim_t = r.t_ns / 1e9 + (offset[0] or 0.0)
        fc = r.forecast
        from companion.decisions import Requirement

        ce, he = r.metric(Requirement.CTE), r.metric(Requirement.HE)
        fcte, fhe = fc(Requirement.CTE), fc(Requirement.HE)
        cycles.append(
            (
                sim_t,
                ce.y if ce else math.nan,
                he.y if he else math.nan,
                fcte.tail_max if fcte else None,
                fhe.tail_max if fhe else None,
            )
        )
        if opts.live_lines:
            print("monitor  " + format_cycle(r, int(sim_t * 1e9)), flush=True)

    log = open(opts.log, "w") if opts.log else None  # noqa: SIM115 - closed below
    live = LiveOptions(
        conn=f"udpin:127.0.0.1:{port}",
        action_enabled=opts.action_enabled,
        time_scale=speedup,
        max_wall_s=duration / speedup + 60.0,
        idle_exit_s=1.5,
    )
    mon = LiveMonitor(cfg, forecasters, live, log, on_cycle, start_emulator, on_sample=on_sample)
    try:
        summary = mon.run()
    finally:
        if log is not None:
            log.close()
        for p in proc:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    emu = _emulator_summary(emu_lines)
    result = DemoResult(
        seed,
        profile,
        speedup,
        opts.action_enabled,
        names,
        emu,
        cf,
        summary.to_json_dict(),
        cycles,
        truth,
    )
    if opts.plot:
        from harness.demo_plot import plot_demo

        result.plot = plot_demo(result, opts.plot)
    return result


def _pump(p: subprocess.Popen, lines: list[str], echo: bool) -> None:
    for line in p.stdout:
        lines.append(line.rstrip("\n"))
        if echo and not line.startswith("{"):
            print("emulator " + line.rstrip(), flush=True)


def _emulator_summary(lines: list[str]) -> dict:
    for line in reversed(lines):
        if line.startswith("{"):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                break
    tail = "\n".join(lines[-5:])
    raise CompanionError(f"the emulator ended without its summary; its last output:\n{tail}")
