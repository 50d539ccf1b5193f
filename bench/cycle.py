"""One control cycle of the monitor: samples in -> decision out, both requirements' forecasters
on one thread.

    python -m bench.cycle --json [--episodes 3] [--live-seconds 20] [--test-forecaster]
    python -m bench.cycle --json --against REV [--rounds 2]   # side by side with commit REV

Inputs are what the emulator sends for simulated taxi runs (sim world + the emulator's telemetry
builder at its rates: GLOBAL_POSITION_INT and ATTITUDE 10 Hz, VFR_HUD 4 Hz, GPS_RAW_INT 5 Hz,
SYSTEM_TIME 4 Hz, EKF 2 Hz, estimator 1 Hz), decoded into typed samples. One control cycle = the
``MonitorCore.feed`` of the estimator output that returns the decision (fusion propagated to its
time, episode tracker, windows, both forecasts, policy, health), timed with ``perf_counter_ns``
over the cycles that ran both forecasts. Telemetry samples are fused as they arrive, between
cycles; their per-sample cost is reported apart (``telemetry_sample_us_*``) and is inside
``cpu_share_10hz``.

- ``p50_ms``, ``p99_ms``, ``max_ms``: per control cycle (samples in -> decision out), wall
  time; ``cpu_p50_ms``/``cpu_p99_ms`` the same cycles' thread CPU time (robust to other
  processes preempting this one on a shared machine).
- ``rss_mb``: resident memory of the companion: a real ``companion --conn`` process beside the
  emulator (``--live-seconds``, default 20 s), read at the end (``uss_mb``: the part unique to
  it, without shared library pages); ``rss_mb_bench_process``: this process, which holds the
  monitor core and the simulator together (with ``--live-seconds 0`` the only one measured).
- ``cpu_share_10hz``: process CPU seconds per simulated second of telemetry for the whole
  monitor path (MAVLink bytes -> Decoder -> core), i.e. the share of one core at real time.
- ``cpu_share_live``: the measured CPU share of that live process running in real time for
  ``--live-seconds`` (the product's own number, sockets and idle polling included).
- ``startup_s``: wall time from starting ``companion --conn udpin:...`` (the shipped models,
  default config; this process plays the autopilot) to the first HEARTBEAT it sends, median of
  ``--startup-runs``: imports, config, loading and checking both models, opening the link;
  ``startup_cpu_s``: that process's CPU time at that moment (robust to a loaded machine).
- ``imports_torch``: whether that live process has torch loaded (read from its memory maps).

``--against REV``: the same measurements for commit REV (a temporary git worktree) and for
this checkout, alternating round by round (``--rounds``), each side's in-process numbers from
its own ``bench.cycle``, the live process of each measured here alike; prints both, the
medians per side and the ratios this / REV.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def _episode_bytes(seed: int, cfg):
    """[(t_ns, raw bytes of all messages of one world step, new_estimate)] for one taxi run."""
    from mavlink_io import messages as m
    from mavlink_io.profiles import profile_info
    from mavlink_io.wire import Encoder
    from sim.emulator_telemetry import DEFAULT_RATES_HZ, TelemetryBuilder
    from sim.scenarios import ScenarioSpace, sample_scenarios
    from sim.world import TaxiWorld

    sc = sample_scenarios(1, seed, ScenarioSpace((-3.0, 3.0), (-3.0, 3.0)))[0]
    w = TaxiWorld([sc], seed=seed, indices=[0])
    tel = TelemetryBuilder(w, cfg.mavlink.estimator)
    info = profile_info(cfg.action.profile)
    enc = Encoder(1, 1)
    iv = {k: 1.0 / v for k, v in DEFAULT_RATES_HZ.items()}
    due = dict.fromkeys(iv, 0.0)
    hb = 0.0
    steps = []
    while not w.done[0] and w.t_s < 400:
        w.step()
        tel.after_step()
        t = w.t_s
        out = []
        if t >= hb:
            hb = t + 1.0
            out.append(m.Heartbeat(info.mav_type, info.autopilot, 129, info.mode("AUTO"), 4))
        for mid in iv:
            if t >= due[mid] - 1e-9:
                due[mid] = max(due[mid] + iv[mid], t)
                out.append(tel.message(mid))
        if w.new_estimate[0]:
            out.extend(tel.estimator())
        steps.append((int(round(t * 1e9)), b"".join(enc.encode(x) for x in out)))
    return steps, w.t_s


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _autopilot_heartbeat() -> bytes:
    from mavlink_io import messages as m
    from mavlink_io.profiles import profile_info
    from mavlink_io.wire import Encoder

    info = profile_info(default_profile())
    return Encoder(1, 1).encode(m.Heartbeat(info.mav_type, info.autopilot, 129, 0, 4))


def default_profile():
    from companion.config import default_config

    return default_config().action.profile


def _startup_s(root: Path | None = None, timeout: float = 60.0) -> tuple[float, float]:
    """Seconds from starting `companion --conn udpin:127.0.0.1:PORT` (the code of ``root``,
    else this checkout; the shipped models, the default config) to the first HEARTBEAT it
    sends. This process plays the autopilot: its heartbeat every 20 ms from the start (the
    monitor announces itself once it has heard one). Returns (wall s, the process's CPU s at
    that moment: what the start-up costs without the other users of a shared machine)."""
    import socket

    import psutil

    from bench.against import tree_env

    root = root or HERE
    hb = _autopilot_heartbeat()
    port = _free_port()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.02)
        cmd = [sys.executable, "-m", "cli", "--conn", f"udpin:127.0.0.1:{port}"]
        cmd += ["--quiet", "--max-seconds", "30"]
        t0 = time.perf_counter()
        p = subprocess.Popen(
            cmd, cwd=root, env=tree_env(root), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        try:
            while time.perf_counter() - t0 < timeout:
                with contextlib.suppress(OSError):  # nothing bound there yet
                    sock.sendto(hb, ("127.0.0.1", port))
                try:
                    data = sock.recv(4096)
                except (TimeoutError, ConnectionRefusedError):
                    if p.poll() is not None:
                        raise RuntimeError(f"monitor exited: {p.stderr.read()[-500:]}") from None
                    continue
                # MAVLink 2 frame: 0xFD, len, incompat, compat, seq, sysid, compid, msgid (3 B)
                if (
                    len(data) >= 10
                    and data[0] == 0xFD
                    and int.from_bytes(data[7:10], "little") == 0
                ):
                    wall = time.perf_counter() - t0
                    return wall, sum(psutil.Process(p.pid).cpu_times()[:2])
            raise RuntimeError("no heartbeat from the monitor")
        finally:
            p.terminate()
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def _live_cpu_share(
    seconds: float, test_forecaster: bool, config: str | None, root: Path | None = None
):
    """(CPU share, (RSS MB, USS MB), torch loaded) of a real `companion --conn` process (the
    code of ``root``, else this checkout) beside a real-time emulator, measured over
    ``seconds`` after a start-up pause."""
    import psutil

    from bench.against import tree_env

    root = root or HERE
    port = _free_port()
    mon_cmd = [sys.executable, "-m", "cli", "--conn", f"udpin:127.0.0.1:{port}"]
    mon_cmd += ["--quiet", "--max-seconds", str(seconds + 60)]
    if config:
        mon_cmd += ["--config", config]
    if test_forecaster:
        mon_cmd.append("--test-forecaster")
    emu_cmd = [sys.executable, "-m", "sim.emulator", "--conn", f"udpout:127.0.0.1:{port}"]
    emu_cmd += ["--seed", "5", "--duration", str(seconds + 60), "--profile", "ardupilot-rover"]
    env = tree_env(root)
    mon = subprocess.Popen(
        mon_cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env, cwd=root
    )
    emu = None
    try:
        # Start measuring once the monitor is up and has forecast (imports and model loading,
        # building the optimised paths included, are start-up, not the 10 Hz steady state).
        end = time.monotonic() + 60
        while time.monotonic() < end and "START: listening" not in mon.stdout.readline():
            pass
        emu = subprocess.Popen(
            emu_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=root
        )
        while time.monotonic() < end and "Taxi run 0 started" not in mon.stdout.readline():
            pass
        time.sleep(12.0)  # past the forecasters' first windows (k = 9 s)
        proc = psutil.Process(mon.pid)
        c0 = sum(proc.cpu_times()[:2])
        t0 = time.monotonic()
        time.sleep(seconds)
        c1 = sum(proc.cpu_times()[:2])
        share = (c1 - c0) / (time.monotonic() - t0)
        rss = proc.memory_info().rss / 2**20, proc.memory_full_info().uss / 2**20
        torch_loaded = any("libtorch" in m.path for m in proc.memory_maps())
    finally:
        for p in (mon, emu):
            if p is None:
                continue
            p.terminate()
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    return share, rss, torch_loaded


def _live_numbers(args, root: Path | None = None) -> dict:
    """The live process's numbers (RSS, USS, CPU share, start-up) for one tree."""
    out = {}
    share, rss, torch_loaded = _live_cpu_share(
        args.live_seconds, args.test_forecaster, args.config, root
    )
    out["cpu_share_live"] = round(share, 4)
    out["rss_mb"], out["uss_mb"] = round(rss[0], 1), round(rss[1], 1)
    out["imports_torch"] = torch_loaded
    _startup_s(root)  # warm-up: bytecode written, files in the page cache, as on a device
    runs = [_startup_s(root) for _ in range(args.startup_runs)]
    walls, cpus = sorted(r[0] for r in runs), sorted(r[1] for r in runs)
    out["startup_s"] = round(walls[len(walls) // 2], 3)
    out["startup_cpu_s"] = round(cpus[len(cpus) // 2], 3)
    out["startup_s_runs"] = [round(x, 3) for x in walls]
    return out


def _goals(out: dict) -> dict:
    return {
        "p99_le_2ms": out.get("p99_ms") is not None and out["p99_ms"] <= 2.0,
        "rss_le_120mib": out["rss_mb"] <= 120,
        "startup_le_1s": out.get("startup_s") is not None and out["startup_s"] <= 1.0,
        # the same on the process's own CPU time (a loaded shared machine stretches wall time)
        "startup_cpu_le_1s": out.get("startup_cpu_s") is not None and out["startup_cpu_s"] <= 1.0,
        "cpu_share_le_10pct": out["cpu_share_10hz"] <= 0.10,
    }


KEYS = ("p50_ms", "p99_ms", "cpu_p50_ms", "cpu_p99_ms", "cpu_share_10hz", "rss_mb", "uss_mb")
KEYS += ("cpu_share_live", "startup_s", "startup_cpu_s")


def _against(args) -> int:
    """This checkout and commit ``args.against`` side by side, alternating rounds."""
    from bench.against import median_of, revision, run_json, worktree

    inner = ["--json", "--live-seconds", "0", "--episodes", str(args.episodes)]
    if args.test_forecaster:
        inner.append("--test-forecaster")
    sides: dict[str, list[dict]] = {"this": [], "against": []}
    with worktree(args.against) as other:
        roots = {"this": HERE, "against": other}
        for _ in range(args.rounds):
            for name in ("against", "this"):
                res = run_json(roots[name], "bench.cycle", inner)
                res.update(_live_numbers(args, roots[name]))
                sides[name].append(res)
        rev = revision(other)
    med = {
        name: {k: median_of(runs, k) for k in KEYS} | {"imports_torch": runs[-1]["imports_torch"]}
        for name, runs in sides.items()
    }
    ratios = {
        k: round(med["this"][k] / med["against"][k], 3)
        for k in KEYS
        if med["this"][k] is not None and med["against"][k]
    }
    goals = _goals(med["this"])
    # p99 no worse: wall time, or thread CPU time (robust to the other users of the machine)
    goals["p99_no_worse"] = min(ratios.get("p99_ms", 9.9), ratios.get("cpu_p99_ms", 9.9)) <= 1.0
    out = {
        "bench": "cycle",
        "against": {"rev": args.against, "commit": rev},
        "this": {"commit": revision(HERE)},
        "rounds": args.rounds,
        "median": med,
        "ratios_this_over_against": ratios,
        "goals_this": goals,
        "runs": sides,
        "load_average_1m": os.getloadavg()[0],
    }
    print(json.dumps(out))
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.cycle", description=__doc__.split("\n")[0])
    p.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    p.add_argument("--episodes", type=int, default=3, help="simulated taxi runs (~200 s each)")
    p.add_argument(
        "--live-seconds",
        type=float,
        default=20.0,
        help="measure a live companion process this long (0: skip; rss_mb is then this one's)",
    )
    p.add_argument("--test-forecaster", action="store_true", help="analytic test model")
    p.add_argument("--config", default=None, help="monitor.yaml (default: built-in defaults)")
    p.add_argument("--startup-runs", type=int, default=3, help="start-ups timed (median)")
    p.add_argument("--against", metavar="REV", help="also measure commit REV, side by side")
    p.add_argument("--rounds", type=int, default=2, help="with --against: alternating rounds")
    args = p.parse_args(argv)
    os.environ.setdefault("MAVLINK20", "1")
    if args.against:
        return _against(args)

    import psutil
    from threadpoolctl import threadpool_info

    from models.threads import set_threads

    set_threads(1)
    from companion.app import load_forecasters
    from companion.config import default_config, load_config
    from companion.core import MonitorCore
    from mavlink_io.decode import Decoder

    cfg = load_config(args.config) if args.config else default_config()
    fc, names = load_forecasters(cfg, args.test_forecaster)
    episodes = [_episode_bytes(1000 + i, cfg) for i in range(args.episodes)]
    # Typed samples in, decision out: each sample's feed() timed on its own. The control cycle
    # is the feed() of the estimator output that returns the CycleResult (fusion propagated to
    # its time, tracker, windows, both forecasts, policy, health); telemetry samples are fused
    # as they arrive, between cycles, and are reported apart.
    cycle_ms: list[float] = []
    cycle_cpu_ms: list[float] = []
    other_us: list[float] = []
    for steps, _dur in episodes:
        core = MonitorCore(cfg, fc)
        dec = Decoder(cfg.mavlink.estimator)
        for t_ns, raw in steps:
            for s in dec.decode_bytes(raw, t_ns):
                c0 = time.thread_time_ns()
                t0 = time.perf_counter_ns()
                r = core.feed(s)
                dt = time.perf_counter_ns() - t0
                dc = time.thread_time_ns() - c0
                if r is not None and len(r.forecasts) == 2:
                    cycle_ms.append(dt / 1e6)
                    cycle_cpu_ms.append(dc / 1e6)
                elif r is None:
                    other_us.append(dt / 1e3)
            core.poll(t_ns)
    # Whole path from bytes, for the CPU share.
    sim_s = 0.0
    cpu0 = time.process_time()
    for steps, dur in episodes:
        core = MonitorCore(cfg, fc)
        dec = Decoder(cfg.mavlink.estimator)
        for t_ns, raw in steps:
            for s in dec.decode_bytes(raw, t_ns):
                core.feed(s)
            core.poll(t_ns)
        sim_s += dur
    cpu = time.process_time() - cpu0
    cycle_ms.sort()
    n = len(cycle_ms)
    out = {
        "bench": "cycle",
        "models": names,
        "shipped_models": not args.test_forecaster,
        "threads": max((i["num_threads"] for i in threadpool_info()), default=1),
        "cycles": n,
        "p50_ms": round(cycle_ms[n // 2], 3) if n else None,
        "p99_ms": round(cycle_ms[min(n - 1, int(0.99 * n))], 3) if n else None,
        "max_ms": round(cycle_ms[-1], 3) if n else None,
        "telemetry_sample_us_p50": round(sorted(other_us)[len(other_us) // 2], 1),
        "telemetry_sample_us_p99": round(sorted(other_us)[int(0.99 * len(other_us))], 1),
        "slowest_ms": [round(x, 3) for x in cycle_ms[-3:]],
        # CPU time of the cycle on this thread: the same work without the other processes'
        # preemption of this shared machine inflating it.
        "cpu_p50_ms": round(sorted(cycle_cpu_ms)[n // 2], 3) if n else None,
        "cpu_p99_ms": round(sorted(cycle_cpu_ms)[min(n - 1, int(0.99 * n))], 3) if n else None,
        "rss_mb_bench_process": round(psutil.Process().memory_info().rss / 2**20, 1),
        "uss_mb_bench_process": round(psutil.Process().memory_full_info().uss / 2**20, 1),
        "cpu_share_10hz": round(cpu / sim_s, 4),
        "telemetry_s": round(sim_s, 1),
        "goals": {},
    }
    if args.live_seconds > 0:
        out.update(_live_numbers(args))
    else:
        out["rss_mb"], out["uss_mb"] = out["rss_mb_bench_process"], out["uss_mb_bench_process"]
    out["goals"] = _goals(out)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
