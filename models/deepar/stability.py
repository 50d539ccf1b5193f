"""How stable DeepAR's sampled quantiles are: the same windows forecast with independent noise.

    python -m models.deepar.stability --model PATH --data PATH [--samples 2000 --repeats 10]

prints one JSON object: for each quantile level, the mean over windows of the standard deviation
of the estimate across repeats (target units), the same relative to the 0.5-0.995 spread, and
how often the alarm decision (max over the horizon of the 0.995 quantile >= 0) flips between
repeats.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def quantile_stability(forecaster, batch, repeats: int = 10) -> dict:
    """Statistics of ``repeats`` independent forecasts of ``batch`` (a WindowBatch)."""
    runs = []
    for r in range(repeats):
        forecaster.reseed(1000 + r)
        runs.append(forecaster.predict_batch(batch))
    a = np.stack(runs)  # (R, B, h, Q)
    std = a.std(axis=0, ddof=1)  # (B, h, Q)
    levels = forecaster.spec.quantiles
    hi, mid = levels.index(0.995), levels.index(0.5)
    spread = np.maximum(a.mean(0)[..., hi] - a.mean(0)[..., mid], 1e-9)
    alarms = a[..., hi].max(axis=2) >= 0  # (R, B)
    flips = float(np.mean(alarms.any(0) & ~alarms.all(0)))
    return {
        "n_samples": forecaster.n_samples,
        "repeats": repeats,
        "n_windows": int(a.shape[1]),
        "std": {repr(q): round(float(std[..., i].mean()), 5) for i, q in enumerate(levels)},
        "std_rel_to_spread_0995": round(float((std[..., hi] / spread).mean()), 5),
        "alarm_flip_fraction_0995": round(flips, 5),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--samples", type=int, nargs="+", default=[500, 2000])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--windows", type=int, default=400)
    args = ap.parse_args(argv)
    from models.artifact import load
    from models.dataset import load_dataset
    from models.threads import set_threads
    from models.windowing import Part, make_windows

    set_threads(1)
    ds = load_dataset(args.data)
    out = {}
    for n in args.samples:
        fc = load(args.model, n_samples=n)
        w = make_windows(ds, fc.spec.schema, fc.spec.context_length, fc.spec.horizon, Part.TEST)
        idx = np.linspace(0, len(w) - 1, min(args.windows, len(w))).astype(int)
        out[str(n)] = quantile_stability(fc, w.batch(idx), args.repeats)
    sys.stdout.write(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
