"""How long the smoke study takes end to end (the CLI, real training of its 40 trials).

    python -m bench.study_smoke --json

Prints one JSON object: ``wall_s`` and ``cpu_s`` (the study process's user + system time) of
`companion study --config configs/study_smoke.yaml`, the load average, and whether the goal
(about 2 minutes on a 2-core machine, the smoke config's own promise) was met. The test
tests/slow/test_study_smoke.py checks what the study produces, not how long it takes.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
GOAL_S = 120.0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.study_smoke", description=__doc__.split("\n")[0]
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    p.add_argument("--config", default="configs/study_smoke.yaml")
    args = p.parse_args(argv)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "cli", "study", "--config", args.config, "--out", d]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        r = subprocess.run(
            [*cmd, "--no-progress"], cwd=REPO, env=env, capture_output=True, text=True
        )
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        sys.stderr.write(f"bench.study_smoke: error: the study failed: {r.stderr.strip()[-500:]}\n")
        return 2
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    out = {
        "bench": "study_smoke",
        "config": args.config,
        "wall_s": round(wall, 1),
        "cpu_s": round(cpu, 1),
        "load_average_1m": os.getloadavg()[0],
        "goal_wall_s": GOAL_S,
        "within_goal": wall <= GOAL_S,
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
