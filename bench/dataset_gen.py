"""Benchmark: time to generate the default 1,996-scenario dataset (seed 0).

    python -m bench.dataset_gen --json [--repeats 3] [--scenarios 1996] [--workers W]

Prints one JSON object: median and all wall-clock times (simulation + Parquet write), the
dataset size and its calibration figures.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.dataset_gen")
    ap.add_argument("--json", action="store_true", help="print one JSON object (default anyway)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenarios", type=int, default=1996)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args(argv)

    from models.dataset import save_dataset
    from sim.generate import generate_dataset
    from sim.stats import dataset_stats

    times, ds = [], None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.parquet"
        for _ in range(max(1, args.repeats)):
            t0 = time.perf_counter()
            ds = generate_dataset(args.scenarios, args.seed, args.workers, progress=False)
            save_dataset(ds, out)
            times.append(time.perf_counter() - t0)
        size = out.stat().st_size
    st = dataset_stats(ds)
    result = {
        "benchmark": "dataset_gen",
        "scenarios": args.scenarios,
        "seed": args.seed,
        "workers": args.workers or os.cpu_count(),
        "cpus": os.cpu_count(),
        "repeats": len(times),
        "median_s": round(statistics.median(times), 3),
        "times_s": [round(t, 3) for t in times],
        "target_s": 60.0,
        "rows": st["rows"],
        "file_bytes": size,
        "mean_duration_s": round(st["mean_duration_s"], 2),
        "frac_cte_violation_test": round(st["frac_cte_violation_test"], 4),
        "frac_he_violation_test": round(st["frac_he_violation_test"], 4),
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
