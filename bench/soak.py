"""Days of uptime: the live monitor against the emulator for H simulated hours, taxi runs back
to back, random faults on every run.

    python -m bench.soak --hours 24 --json [--seed 0] [--test-forecaster]

In-process (harness/loopback.py): ``companion.app.LiveMonitor``, the live loop itself, stepped
once per world step (50 ms) on an injected clock against ``sim.emulator.Emulator`` over
in-process MAVLink links (the same bytes and parsers as UDP), with a ground station on the
emulator's second link. Why not two processes over UDP at a speed-up: 24 simulated hours
need a speed-up of ~50 to finish in half an hour, where both processes' pacing (sleeps of
1 ms) and the monitor's time-scaled clock turn scheduling jitter on this shared 2-core
machine into seconds of simulated lateness; in one process the clock is exact and the run
is as fast as the CPU allows. Only the sockets differ from the live path.

Each taxi run draws its faults (seeded): GPS dropouts, packet loss, garbage on the link,
estimator silence and NaN outputs, a link loss, sometimes an autopilot reboot; between runs
the aircraft brakes, stands 10 s, and starts the next run where it stopped laterally.

Prints one JSON object: RSS at start, after the first simulated hour (allocations that warm up
once: model buffers, caches; growth is counted from there), per hour and at the end; control
cycles; forecaster deadline misses; the p99 of the monitor's step time on control cycles per
hour (wall clock, and thread CPU time, which the shared machine's load does not inflate);
the same p99 normalised by the machine's speed in that hour (below); what the ground station
received per hour and by kind; crashes (exceptions out of the loop:
the monitor is restarted, as systemd would, and the run goes on); faults injected; link
events; and the goals of issue 14 section 5.

Why a normalised p99: on a shared machine the same hour's work (same seed) measured a CPU-time
p99 up to 37 % apart in two runs, and one quiet run's hours ranged 2.5-4.3 ms with no trend;
the machine's speed (other tenants, the SMT sibling's load, caches) moves thread CPU time too.
So every ``REFERENCE_EVERY`` control cycles the soak also times a fixed reference workload, one
forecast of the first window the monitor forecast (the cycle's main cost), outside the
monitor's step; an hour's p99 divided by the median reference time of the same hour says how
the monitor's cycle grows with uptime with the machine's speed cancelled. Both are reported;
the goal is checked on both.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import os
import sys
import time
import traceback

import numpy as np

GOALS = {"crashes": 0, "rss_growth_mib": 5.0, "deadline_misses": 0, "p99_vs_first_hour": 0.20}
REFERENCE_EVERY = 10  # control cycles between two timings of the reference workload
# Each hour's CPU step times also go into a fixed log-spaced histogram (constant memory), so
# that the first and the last QUARTER_H hours can be pooled: a p99 over ~20,000 cycles, where
# one hour's ~3,300 leave its p99 to the 33 slowest cycles and the machine's tail.
HIST_EDGES_MS = np.geomspace(0.01, 1000.0, 2001)  # 0.58 % wide bins
QUARTER_H = 6
_REST_S = 10.0


def rss_mib() -> float:
    """Resident set size of this process (MiB), from /proc (psutil where that is missing)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        import psutil

        return psutil.Process().memory_info().rss / 2**20


def draw_faults(rng: np.random.Generator, run_s: float = 200.0):
    """Random faults for one taxi run (times in the run's simulated seconds)."""
    from sim.emulator_config import FaultConfig

    def intervals(max_n: int, lo: float, hi: float) -> tuple[tuple[float, float], ...]:
        out = []
        for _ in range(int(rng.integers(0, max_n + 1))):
            a = float(rng.uniform(5.0, run_s - 20.0))
            out.append((a, a + float(rng.uniform(lo, hi))))
        return tuple(sorted(out))

    return FaultConfig(
        gps_dropouts=intervals(2, 1.0, 5.0),
        estimator_silences=intervals(1, 2.0, 6.0),
        packet_loss=float(rng.choice([0.0, rng.uniform(0.01, 0.05)])),
        garbage_hz=float(rng.choice([0.0, rng.uniform(0.5, 2.0)])),
        estimator_nan=float(rng.choice([0.0, rng.uniform(0.05, 0.2)])),
        link_losses=intervals(1, 1.0, 15.0),
        reboots=(float(rng.uniform(20.0, run_s - 30.0)),) if rng.random() < 0.1 else (),
    )


class _Timed:
    """A forecaster whose predict() thread CPU time is counted against the deadline: the
    live path measures its deadline on the wall clock, which a loaded shared machine
    inflates; this says whether the forecaster itself would have been late."""

    def __init__(self, f, deadline_ns: int) -> None:
        self._f = f
        self.spec = f.spec
        self.deadline_ns = deadline_ns
        self.calls = 0
        self.over = 0
        self.max_ns = 0
        self.sample = None  # the first window it was given: the reference workload's input

    def predict(self, window):
        if self.sample is None:
            self.sample = copy.deepcopy(window)
        t0 = time.thread_time_ns()
        out = self._f.predict(window)
        dt = time.thread_time_ns() - t0
        self.calls += 1
        self.over += dt > self.deadline_ns
        self.max_ns = max(self.max_ns, dt)
        return out

    def reference_cpu_ms(self) -> float | None:
        """Thread CPU time (ms) of one forecast of the saved window, outside the monitor: how
        fast the machine is right now (not counted as the monitor's work)."""
        if self.sample is None:
            return None
        t0 = time.thread_time_ns()
        self._f.predict(self.sample)
        return (time.thread_time_ns() - t0) / 1e6

    def predict_batch(self, batch):
        return self._f.predict_batch(batch)


def _p99(xs: list[float]) -> float | None:
    return float(np.percentile(xs, 99)) if xs else None


def hist_p99(counts: np.ndarray) -> float | None:
    """The 99th percentile of the times counted in a HIST_EDGES_MS histogram (the upper edge of
    the bin it falls in: at most 0.58 % high); None when empty or beyond the last edge."""
    n = int(counts.sum())
    if n == 0:
        return None
    k = int(np.searchsorted(np.cumsum(counts), 0.99 * n, side="left"))
    if k == 0 or k > len(HIST_EDGES_MS) - 1:
        return None
    return float(HIST_EDGES_MS[k])


class _Hour:
    """One simulated hour's counts; its step times are kept only until the hour ends."""

    def __init__(self) -> None:
        self.step_ms: list[float] = []
        self.step_cpu_ms: list[float] = []
        self.ref_cpu_ms: list[float] = []  # the reference workload's times (REFERENCE_EVERY)
        self.cycles = 0
        self.gcs_texts = 0
        self.alerts: dict[str, int] = {}
        self.p99: float | None = None
        self.p99_cpu: float | None = None
        self.ref_median: float | None = None
        self.hist_cpu = np.zeros(len(HIST_EDGES_MS) + 1, np.int64)  # under, bins..., over

    def close(self) -> None:
        """The hour is over: its p99s and the reference's median, and its step times freed
        (24 hours of them were ~5 MiB, counted in the RSS growth of the process that also runs
        the monitor)."""
        self.p99, self.p99_cpu = _p99(self.step_ms), _p99(self.step_cpu_ms)
        if self.step_cpu_ms:
            idx = np.searchsorted(HIST_EDGES_MS, self.step_cpu_ms, side="right")
            self.hist_cpu += np.bincount(idx, minlength=len(self.hist_cpu))
        self.ref_median = float(np.median(self.ref_cpu_ms)) if self.ref_cpu_ms else None
        self.step_ms, self.step_cpu_ms, self.ref_cpu_ms = [], [], []

    @property
    def p99_normalised(self) -> float | None:
        """The hour's CPU-time p99 in units of the reference workload measured in the same
        hour (module docstring: the machine's speed, which varies, cancels)."""
        if self.p99_cpu is None or not self.ref_median:
            return None
        return self.p99_cpu / self.ref_median


def soak(hours: float, seed: int, cfg, forecasters, progress: bool = True) -> dict:
    from companion.app import LiveOptions
    from harness.loopback import Loopback
    from mavlink_io.profiles import AutopilotProfile
    from sim.emulator_config import EmulatorConfig
    from sim.scenarios import ScenarioSpace, sample_scenarios

    deadline_ns = int(cfg.health.forecaster_deadline_ms * 1e6)
    forecasters = {r: _Timed(f, deadline_ns) for r, f in forecasters.items()}
    reference = next(iter(forecasters.values()))
    rng = np.random.default_rng([seed, 0x50A4])
    n_scen = 1000
    scen = sample_scenarios(n_scen, seed, ScenarioSpace((-3.0, 3.0), (-3.0, 3.0)))
    profile = cfg.action.profile
    if profile not in (AutopilotProfile.ARDUPILOT_ROVER, AutopilotProfile.ARDUPILOT_PLANE):
        profile = AutopilotProfile.ARDUPILOT_ROVER
    devnull = open(os.devnull, "w")  # noqa: SIM115 - the cycle log is written, then dropped

    def new_loopback(faults):
        emu = EmulatorConfig(profile=profile, seed=seed, scenario=scen[0], faults=faults)
        return Loopback(
            cfg, forecasters, emu, LiveOptions(conn="mem:companion"), log_stream=devnull
        )

    runs, faults_n = (
        0,
        dict.fromkeys(
            (
                "gps_dropouts",
                "estimator_silences",
                "link_losses",
                "reboots",
                "packet_loss",
                "garbage",
                "estimator_nan",
            ),
            0,
        ),
    )

    def count(f):
        for k in ("gps_dropouts", "estimator_silences", "link_losses", "reboots"):
            faults_n[k] += len(getattr(f, k))
        faults_n["packet_loss"] += f.packet_loss > 0
        faults_n["garbage"] += f.garbage_hz > 0
        faults_n["estimator_nan"] += f.estimator_nan > 0

    f0 = draw_faults(rng)
    count(f0)
    lb = new_loopback(f0)
    total_steps = int(round(hours * 3600.0 * 1e9 / lb.dt_ns))
    steps_per_hour = int(round(3600.0 * 1e9 / lb.dt_ns))
    per_hour = [_Hour()]
    rss = [rss_mib()]
    rss_after_warmup = None
    crashes: list[str] = []
    misses_before = 0
    summaries = []
    resting_until = None
    t_wall0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=round(hours, 3), desc="soak (simulated h)", unit="h", file=sys.stderr)
    for step in range(total_steps):
        h = per_hour[-1]
        em = lb.emulator
        try:
            em.step()
            lb.clock.advance(lb.dt_ns)
            c0 = lb.monitor.cycles
            w0, p0 = time.perf_counter_ns(), time.thread_time_ns()
            lb.monitor.step()
            w1, p1 = time.perf_counter_ns(), time.thread_time_ns()
            lb.gcs.step(lb.t_s)
            if lb.monitor.cycles > c0:
                h.cycles += lb.monitor.cycles - c0
                h.step_ms.append((w1 - w0) / 1e6)
                h.step_cpu_ms.append((p1 - p0) / 1e6)
                if h.cycles % REFERENCE_EVERY == 0:
                    ref = reference.reference_cpu_ms()
                    if ref is not None:
                        h.ref_cpu_ms.append(ref)
        except Exception:  # noqa: BLE001 - a crash is what this benchmark counts
            crashes.append(traceback.format_exc(limit=6))
            misses_before += _deadline_misses(lb)
            summaries.append(_close(lb))
            f = draw_faults(rng)
            count(f)
            lb = new_loopback(f)  # restarted, as systemd would
            continue
        texts = lb.gcs.texts
        if texts:
            for _t, src, _sev, text in texts:
                if src[1] == cfg.mavlink.component_id:  # ours, not the autopilot's own
                    h.gcs_texts += 1
                    key = _kind(text)
                    h.alerts[key] = h.alerts.get(key, 0) + 1
            texts.clear()  # counted, not kept: the benchmark must not grow either
        # ... nor the emulator, which keeps every STATUSTEXT it received for its summary
        # (~700 an hour here: 8 MiB a day in this process, none of it the monitor's)
        lb.emulator.received_texts.clear()
        if resting_until is None and em.finished:
            lb.emulator.world.brake[0] = True
            resting_until = lb.t_s + _REST_S
        elif resting_until is not None and lb.t_s >= resting_until:
            runs += 1
            i = runs % n_scen
            f = draw_faults(rng)
            count(f)
            lb.next_run(scen[i], seed + runs, f)
            resting_until = None
        if (step + 1) % steps_per_hour == 0:
            rss.append(rss_mib())
            if rss_after_warmup is None:
                rss_after_warmup = rss[-1]
            per_hour[-1].close()
            per_hour.append(_Hour())
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - t_wall0
    misses = misses_before + _deadline_misses(lb)
    summaries.append(_close(lb))
    rss.append(rss_mib())
    per_hour[-1].close()
    hours_done = [hh for hh in per_hour if hh.cycles]
    p99 = [hh.p99 for hh in hours_done]
    p99_cpu = [hh.p99_cpu for hh in hours_done]
    first = p99[0] if p99 else None
    worst = max(abs(p / first - 1.0) for p in p99) if first else None
    first_cpu = p99_cpu[0] if p99_cpu else None
    worst_cpu = max(abs(p / first_cpu - 1.0) for p in p99_cpu) if first_cpu else None
    p99_norm = [hh.p99_normalised for hh in hours_done]
    ok_norm = [p for p in p99_norm if p is not None]
    first_norm = ok_norm[0] if ok_norm else None
    worst_norm = max(abs(p / first_norm - 1.0) for p in ok_norm) if first_norm else None
    q = min(QUARTER_H, len(hours_done) // 2)
    pooled_first = pooled_last = None
    if q:
        pooled_first = hist_p99(sum(hh.hist_cpu for hh in hours_done[:q]))
        pooled_last = hist_p99(sum(hh.hist_cpu for hh in hours_done[-q:]))
    start = rss_after_warmup if rss_after_warmup is not None else rss[0]
    growth = rss[-1] - start
    link = {}
    for s in summaries:
        for k, v in s.link.items():
            link[k] = link.get(k, 0) + v
    out = {
        "bench": "soak",
        "in_process": True,
        "note": "harness/loopback.py: the live loop (LiveMonitor) on an injected clock against "
        "the emulator over in-process links; only the sockets differ from the live path",
        "hours": hours,
        "seed": seed,
        "wall_s": round(wall, 1),
        "simulated_per_wall": round(hours * 3600.0 / wall, 1),
        "taxi_runs": runs + 1,
        "cycles": sum(hh.cycles for hh in per_hour),
        "deadline_misses": misses,  # as the live monitor counts them: wall clock per forecast
        "deadline_misses_cpu_time": sum(f.over for f in forecasters.values()),
        "forecasts": sum(f.calls for f in forecasters.values()),
        "forecast_cpu_ms_max": round(max(f.max_ns for f in forecasters.values()) / 1e6, 2),
        "forecaster_deadline_ms": cfg.health.forecaster_deadline_ms,
        "crashes": len(crashes),
        "crash_tracebacks": crashes[:3],
        "rss_mib": {
            "at_start": round(rss[0], 1),
            "after_first_hour": round(start, 1),
            "at_end": round(rss[-1], 1),
            "growth_after_first_hour": round(growth, 2),
            "per_hour": [round(x, 1) for x in rss],
        },
        "cycle_step_ms_p99_per_hour": [round(x, 3) for x in p99],
        "cycle_step_cpu_ms_p99_per_hour": [round(x, 3) for x in p99_cpu],
        "p99_max_relative_change_vs_first_hour": None if worst is None else round(worst, 3),
        "p99_cpu_max_relative_change_vs_first_hour": None
        if worst_cpu is None
        else round(worst_cpu, 3),
        # the machine's speed per hour: median CPU ms of one forecast of a fixed window
        "reference_cpu_ms_median_per_hour": [
            None if hh.ref_median is None else round(hh.ref_median, 3) for hh in hours_done
        ],
        "cycle_step_cpu_p99_normalised_per_hour": [
            None if p is None else round(p, 3) for p in p99_norm
        ],
        "p99_normalised_max_relative_change_vs_first_hour": None
        if worst_norm is None
        else round(worst_norm, 3),
        # the uptime trend with the tail pooled: CPU p99 of the first and of the last q hours
        "pooled_hours": q,
        "cycle_step_cpu_ms_p99_first_hours": pooled_first,
        "cycle_step_cpu_ms_p99_last_hours": pooled_last,
        "p99_last_over_first_hours": None
        if not (pooled_first and pooled_last)
        else round(pooled_last / pooled_first, 3),
        "ground_station_texts_per_hour": [hh.gcs_texts for hh in hours_done],
        "ground_station_texts_by_kind": _merge([hh.alerts for hh in per_hour]),
        "faults_injected": faults_n,
        "link": link,
        "load_average_1m": os.getloadavg()[0],
        "models": {r.value: f.spec.kind for r, f in forecasters.items()},
        "cpu_count": os.cpu_count(),
    }
    out["goals"] = {
        "crashes_0": len(crashes) == 0,
        "rss_growth_le_5_mib": growth <= GOALS["rss_growth_mib"],
        "deadline_misses_0": misses == 0,
        "p99_within_20_percent_of_first_hour": worst is not None
        and worst <= GOALS["p99_vs_first_hour"],
        "p99_normalised_within_20_percent_of_first_hour": worst_norm is not None
        and worst_norm <= GOALS["p99_vs_first_hour"],
    }
    return out


def _kind(text: str) -> str:
    """A STATUSTEXT's kind for counting: 'HEALTH <issue>', 'CTE breach', 'Link:', ..."""
    words = text.split()
    if not words:
        return ""
    if words[0] == "HEALTH":
        return " ".join(words[:3]) if words[1:2] == ["ok:"] else " ".join(words[:2])
    return " ".join(words[:2]) if words[0] in ("CTE", "HE", "Action") else words[0]


def _merge(dicts: list[dict[str, int]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for d in dicts:
        for k, v in d.items():
            out[k] = out.get(k, 0) + v
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def _deadline_misses(lb) -> int:
    return sum(s.deadline_misses for s in lb.monitor.core._slots)


def _close(lb):
    try:
        return lb.close()
    except Exception:  # noqa: BLE001 - a monitor that crashed may not summarise
        return dataclasses.make_dataclass("S", [("link", dict)])({})


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.soak", description=__doc__.split("\n")[0])
    p.add_argument("--hours", type=float, default=1.0, help="simulated hours (default 1)")
    p.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", default=None, help="monitor.yaml (default: built-in defaults)")
    p.add_argument("--test-forecaster", action="store_true", help="analytic test model")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    if not (args.hours > 0 and math.isfinite(args.hours)):
        sys.stderr.write(f"bench.soak: error: --hours {args.hours}: expected > 0\n")
        return 2
    from companion.app import load_forecasters
    from companion.config import default_config, load_config
    from models.threads import set_threads

    set_threads(1)
    cfg = load_config(args.config) if args.config else default_config()
    fc, _names = load_forecasters(cfg, args.test_forecaster)
    print(json.dumps(soak(args.hours, args.seed, cfg, fc, not args.quiet)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
