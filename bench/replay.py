"""Replay speed: a 200 s log with 10 Hz telemetry through the monitor core, both requirements.

    python -m bench.replay --json
    python -m bench.replay --json --against REV [--rounds 2]   # side by side with commit REV

``--speed X`` adds a replay paced at X times real time and the factor it reached (the timing
goal the unit tests leave to this benchmark). Prints one JSON object: ``wall_s`` (replay of the file: parse + decode + core + forecasts,
best of ``--repeat``; model loading is excluded and reported as ``model_load_s``), ``realtime_factor`` (log seconds per wall second), the same on CPU time
(``cpu_s``, ``realtime_factor_cpu``) with the load average, the log's size, how
many samples/cycles/forecasts ran, the split of the time (parse+decode alone), and which
forecasters were used per requirement (``model_sources``: the shipped TFT defaults, or
``--model`` artifacts). A shipped model that does not load is an error (one line, status 2),
never a silent switch to another forecaster: the analytic test forecaster runs only when
asked for with ``--test-forecaster``, and the JSON says so.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path


def _forecasters(model_args, test_forecaster: bool = False):
    """(forecasters, {req: source}) where source says what each requirement runs. A failing
    load raises (models.errors.ModelError: one line on stderr)."""
    from companion.config import default_config
    from companion.decisions import Requirement
    from replay.run import load_forecasters, load_model

    if model_args:
        fc = load_forecasters(default_config(), model_args)
        return fc, {r.value: "--model" for r in fc}
    kind = "analytic" if test_forecaster else "default"
    fc = {req: load_model(f"{kind}:{req.value}") for req in (Requirement.CTE, Requirement.HE)}
    what = "analytic trend (--test-forecaster, plumbing only)" if test_forecaster else None
    return fc, {r.value: what or "shipped default" for r in fc}


KEYS = ("wall_s", "realtime_factor", "cpu_s", "realtime_factor_cpu", "model_load_s")


def _against(args) -> int:
    """This checkout's bench.replay and commit ``args.against``'s, alternating rounds (each
    tree's own benchmark on its own code; the same log and the shipped models)."""
    from bench.against import median_of, revision, run_json, worktree

    inner = ["--json", "--repeat", str(args.repeat), "--duration", str(args.duration)]
    inner += ["--telemetry-hz", str(args.telemetry_hz)]
    sides: dict[str, list[dict]] = {"this": [], "against": []}
    with worktree(args.against) as other:
        roots = {"this": Path(__file__).resolve().parents[1], "against": other}
        for _ in range(args.rounds):
            for name in ("against", "this"):
                sides[name].append(run_json(roots[name], "bench.replay", inner))
        rev = revision(other)
    med = {name: {k: median_of(runs, k) for k in KEYS} for name, runs in sides.items()}
    ratios = {k: round(med["this"][k] / med["against"][k], 3) for k in KEYS if med["against"][k]}
    out = {
        "bench": "replay",
        "against": {"rev": args.against, "commit": rev},
        "this": {"commit": revision(roots["this"])},
        "rounds": args.rounds,
        "median": med,
        "ratios_this_over_against": ratios,
        "replay_speed_no_worse": ratios["realtime_factor_cpu"] >= 1.0
        or ratios["realtime_factor"] >= 1.0,
        "runs": sides,
        "load_average_1m": os.getloadavg()[0],
    }
    print(json.dumps(out))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.replay")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float, default=200.0, help="log length, s")
    ap.add_argument("--telemetry-hz", type=float, default=10.0)
    ap.add_argument(
        "--model", action="append", help="model artifacts instead of the shipped defaults"
    )
    ap.add_argument(
        "--test-forecaster",
        action="store_true",
        help="the analytic test forecaster instead of the shipped models (plumbing only)",
    )
    ap.add_argument(
        "--speed",
        type=float,
        default=None,
        metavar="X",
        help="also replay paced at X times real time and report the factor reached "
        "(goal: within 5 %% of X)",
    )
    ap.add_argument("--against", metavar="REV", help="also run commit REV's, side by side")
    ap.add_argument("--rounds", type=int, default=2, help="with --against: alternating rounds")
    args = ap.parse_args(argv)
    if args.against:
        return _against(args)
    from models.threads import set_threads

    set_threads(1)
    t_load = time.perf_counter()
    from models.errors import ModelError

    try:
        forecasters, sources = _forecasters(args.model, args.test_forecaster)
    except ModelError as exc:
        sys.stderr.write(f"bench.replay: error: {exc}\n")
        return 2
    model_load_s = time.perf_counter() - t_load

    from threadpoolctl import threadpool_info

    from companion.config import default_config
    from replay.driver import replay_file
    from replay.sources import make_source
    from replay.synth import VIOLATING, synth_packets, write_tlog

    cfg = default_config()
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "bench.tlog"
        scenario, seed, index = VIOLATING
        # The run itself lasts ~185 s; a stationary pre-roll pads the log to the duration.
        packets = list(synth_packets(scenario, seed, index, telemetry_hz=args.telemetry_hz))
        run_s = (packets[-1][0] - packets[0][0]) / 1e6
        pre = max(0.0, args.duration - run_s)
        packets = list(
            synth_packets(scenario, seed, index, telemetry_hz=args.telemetry_hz, preroll_s=pre)
        )
        n_packets = write_tlog(log, packets)
        parse, parse_cpu = [], []
        for _ in range(args.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            src = make_source(log)
            n_samples = sum(1 for _ in src.samples())
            parse.append(time.perf_counter() - t0)
            parse_cpu.append(time.process_time() - c0)
        walls, cpus, run = [], [], None
        for _ in range(args.repeat):
            c0 = time.process_time()
            run = replay_file(log, cfg, forecasters)
            cpus.append(time.process_time() - c0)
            walls.append(run.wall_s)
        size = log.stat().st_size
        # Where the CPU time goes: the core on pre-decoded samples, without and with models.
        import dataclasses

        from replay.driver import drive, make_core

        samples = list(make_source(log).samples())
        off = dataclasses.replace(
            cfg,
            cte=dataclasses.replace(cfg.cte, enabled=False),
            he=dataclasses.replace(cfg.he, enabled=False),
        )
        split = {}
        for name, c, f in (("core_cpu_s", off, {}), ("core_and_models_cpu_s", cfg, forecasters)):
            best = math.inf
            for _ in range(args.repeat):
                core = make_core(c, f)
                c0 = time.process_time()
                drive(core, samples)
                best = min(best, time.process_time() - c0)
            split[name] = best
        paced = None
        if args.speed:
            p = replay_file(log, cfg, forecasters, speed=args.speed)
            got = p.log_duration_s / p.wall_s
            paced = {
                "speed": args.speed,
                "realtime_factor": got,
                "relative_error": got / args.speed - 1.0,
                "within_5_percent": abs(got / args.speed - 1.0) <= 0.05,
            }
    wall = min(walls)
    out = {
        "bench": "replay",
        "log_s": run.log_duration_s,
        "telemetry_hz": args.telemetry_hz,
        "packets": n_packets,
        "log_bytes": size,
        "samples": n_samples,
        "cycles": len(run.cycles),
        "forecasts": sum(len(c.forecasts) for c in run.cycles),
        "wall_s": wall,
        # Loading the forecasters happens once, before any replay: not in wall_s, reported here.
        "wall_s_includes_model_load": False,
        "model_load_s": model_load_s,
        "realtime_factor": run.log_duration_s / wall,
        # CPU time of this process: what the replay costs on an otherwise idle core (the
        # shared machine's wall time includes waiting for other users' work).
        "cpu_s": min(cpus),
        "realtime_factor_cpu": run.log_duration_s / min(cpus),
        "load_average_1m": os.getloadavg()[0],
        "goal_realtime_factor": 500.0,
        "parse_decode_s": min(parse),
        "core_and_forecast_s": max(0.0, wall - min(parse)),
        "cpu_split_s": {
            "parse_decode": min(parse_cpu),
            "core_without_models": split["core_cpu_s"],
            "models": split["core_and_models_cpu_s"] - split["core_cpu_s"],
        },
        "paced": paced,
        "batched_forecasts": False,
        "models": {r.value: f.spec.kind for r, f in forecasters.items()},
        "model_files": args.model,
        "model_sources": sources,
        "models_are_defaults": all(v == "shipped default" for v in sources.values()),
        "repeat": args.repeat,
        "blas_threads": max((i["num_threads"] for i in threadpool_info()), default=1),
        "imports_torch": "torch" in sys.modules,
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
    }
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:>22}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
