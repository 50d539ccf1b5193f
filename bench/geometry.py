"""Per-fix cost of the centerline projection the fusion runs on every GLOBAL_POSITION_INT.

    python -m bench.geometry --json [--fixes 20000] [--repeat 5]

One vehicle's fixes in time order (10 Hz at 10 m/s, 1 m apart, +-4 m of lateral wander) on
three paths: the KMWH 04 runway (``Runway.to_runway_scalar`` and its ``RunwayCursor``), a taxi
route with three 90 deg turns (30 m fillets) and the ADS's lake circuit (laps counted). Each
time is the best of ``--repeat`` passes (microseconds per fix; best-of is the least disturbed
by other processes on a shared machine); ``first_fix_us`` is a cursor's first projection (a
search of the whole path); ``ratio_*`` are a track's per-fix time over the runway cursor's,
measured side by side in one run.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np


def _fixes(path, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    s = np.arange(n, dtype=float)
    if not path.closed:
        s = np.mod(s, path.length_m)
    off = 4.0 * np.sin(s / 37.0) + rng.normal(0.0, 0.3, n)
    lat, lon = path.from_path(s, off)
    return list(zip(np.atleast_1d(lat).tolist(), np.atleast_1d(lon).tolist(), strict=True))


def _per_fix_us(fn, fixes, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter_ns()
        for lat, lon in fixes:
            fn(lat, lon)
        best = min(best, (time.perf_counter_ns() - t0) / len(fixes) / 1e3)
    return round(best, 3)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.geometry", description=__doc__.split("\n")[0])
    p.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    p.add_argument("--fixes", type=int, default=20000)
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args(argv)

    from geometry import KMWH_04, LAKE_CIRCUIT, Track
    from geometry.enu import EnuFrame

    frame = EnuFrame(47.25, -119.30, 360.0)
    pts = [(0, 0), (0, 200), (150, 200), (150, 350), (400, 350)]
    lat, lon = frame.from_enu(
        np.array([p[0] for p in pts], float), np.array([p[1] for p in pts], float)
    )
    taxi = Track(
        "taxi route", list(zip(lat.tolist(), lon.tolist(), strict=True)), 23.0, False, 30.0, 360.0
    )
    out: dict = {"bench": "geometry", "fixes": args.fixes, "repeat": args.repeat}
    rw_fixes = _fixes(KMWH_04, min(args.fixes, int(KMWH_04.length_m)))
    out["runway_to_runway_scalar_us"] = _per_fix_us(KMWH_04.to_runway_scalar, rw_fixes, args.repeat)
    cur = KMWH_04.cursor()
    out["runway_cursor_us"] = _per_fix_us(cur.project, rw_fixes, args.repeat)
    for name, tr in (("taxi_route", taxi), ("circuit", LAKE_CIRCUIT)):
        fixes = _fixes(tr, args.fixes if tr.closed else min(args.fixes, int(tr.length_m)))
        cur = tr.cursor()
        out[f"{name}_cursor_us"] = _per_fix_us(cur.project, fixes, args.repeat)
        out[f"{name}_segments"] = tr.n_segments
        t0 = time.perf_counter_ns()
        tr.cursor().project(*fixes[len(fixes) // 2])
        out[f"{name}_first_fix_us"] = round((time.perf_counter_ns() - t0) / 1e3, 1)
        out[f"ratio_{name}_over_runway_cursor"] = round(
            out[f"{name}_cursor_us"] / out["runway_cursor_us"], 2
        )
    if LAKE_CIRCUIT.closed:
        cur = LAKE_CIRCUIT.cursor()
        for la, lo in _fixes(LAKE_CIRCUIT, args.fixes):
            cur.project(la, lo)
        out["circuit_laps_counted"] = round(cur.progress_m / LAKE_CIRCUIT.length_m, 2)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
