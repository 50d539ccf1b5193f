"""Single-window inference latency of the four forecasters on ONE CPU thread, side by side with
pytorch-forecasting's TemporalFusionTransformer of the same size (development-only dependency).

    python -m bench.latency --json

prints one JSON object keyed by model name (``tft``, ``mqcnn``, ``seq2seq``, ``deepar``,
``pytorch_forecasting_tft`` = its user-facing ``predict`` on a one-window frame,
``pytorch_forecasting_tft_forward`` = a bare forward on a prepared batch), each with ``p50_ms``,
``p99_ms``, ``mean_ms``, ``param_mb`` (parameter memory, MiB), ``peak_rss_increase_mb`` (peak
resident memory of the measuring process above its post-import level, MiB) and ``n`` calls;
``cpu_p50_ms`` / ``cpu_p99_ms`` are the same calls in thread CPU time (preemption left out: on
a shared, loaded machine the wall-clock p99 is mostly other processes' time slices).
Our models are measured through ``Forecaster.predict`` (normalisation, the optimised path (the
TFT's NumPy engine, TorchScript for the others), output
de-normalisation included) at the study's sizes (TFT state 160, 4 heads; h = 3, cm = 3) with
untrained weights (latency does not depend on their values). ``tft`` uses the static-context
cache the live monitor gets for free within an episode; ``p50_ms_no_cache`` / ``p99_ms_no_cache``
recompute the static part on every call. ``tft_default_cte`` is the shipped, trained default
(its own state size) with ``load_s``, the time ``models.load_default`` takes. Each model runs in its own subprocess so peak memory is
its own.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import time

OURS = ("tft", "mqcnn", "seq2seq", "deepar")
SHIPPED = ("tft_default_cte",)  # the shipped default (trained, its own size)
PF = ("pytorch_forecasting_tft_forward", "pytorch_forecasting_tft")
K, H = 9, 3


def _one_thread() -> None:
    import torch

    from models.threads import set_threads

    set_threads(1)
    with contextlib.suppress(RuntimeError):
        torch.set_num_interop_threads(1)


def _rss_mb() -> float:
    import psutil

    return psutil.Process().memory_info().rss / 2**20


def _peak_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def _timed(fn, n: int, warmup: int, before=None) -> dict:
    """Wall-clock (``perf_counter_ns``) percentiles of ``n`` calls after ``warmup`` calls, with
    the garbage collector off while timing (a collection inside one call is not the model's
    latency). ``cpu_*``: the same calls in thread CPU time, which leaves out the time the
    thread was preempted: on a shared machine the gap between the two is other processes."""
    import gc

    import numpy as np

    for _ in range(warmup):
        if before:
            before()
        fn()
    wall = np.empty(n, np.int64)
    cpu = np.empty(n, np.int64)
    clock, tclock = time.perf_counter_ns, time.thread_time_ns
    gc.collect()
    gc.disable()
    try:
        for i in range(n):
            if before:
                before()
            c0 = tclock()
            t0 = clock()
            fn()
            wall[i] = clock() - t0
            cpu[i] = tclock() - c0
    finally:
        gc.enable()
    ms, cms = wall / 1e6, cpu / 1e6
    return {
        "p50_ms": round(float(np.percentile(ms, 50)), 4),
        "p99_ms": round(float(np.percentile(ms, 99)), 4),
        "mean_ms": round(float(ms.mean()), 4),
        "cpu_p50_ms": round(float(np.percentile(cms, 50)), 4),
        "cpu_p99_ms": round(float(np.percentile(cms, 99)), 4),
        "n": n,
    }


def _param_mb(module) -> float:
    return round(sum(p.numel() * p.element_size() for p in module.parameters()) / 2**20, 3)


def _ours(kind: str, n: int) -> dict:
    import numpy as np

    from models.api import QUANTILES, FeatureSchema, ForecastSpec, Window
    from models.artifact import dims_for
    from models.config import PRESETS
    from models.registry import build_module
    from models.runtime import TorchForecaster
    from models.synthetic import make_dataset
    from models.windowing import Normalizer, Part, make_windows

    ds = make_dataset(4, 60, seed=0)
    schema = FeatureSchema.for_target("cte")
    base = _rss_mb()
    load_s = None
    if kind == "tft_default_cte":
        from models import load_default
        from models.artifact import load_torch

        t0 = time.perf_counter()
        fc = load_default("cte")  # what the monitor runs: NumPy, no torch
        load_s = time.perf_counter() - t0
        module, kind, schema = load_torch("default:cte").module, "tft", fc.spec.schema
    else:
        spec = ForecastSpec(kind, "cte", H, K // H, 1.0, QUANTILES, schema)
        params = PRESETS[kind]["paper"]
        module = build_module(kind, dims_for(spec), params)
        fc = TorchForecaster(module, spec, Normalizer.fit(ds, schema), params=params)
    k, h = fc.spec.context_length, fc.spec.horizon  # the model's own window and inputs
    w = make_windows(ds, schema, k, h, Part.TEST)
    window = Window(w.y_past[0], w.past_real[0], w.static_cat[0], w.static_real[0])
    out = fc.predict(window)
    assert out.shape == (h, len(QUANTILES)) and np.all(np.diff(out, axis=-1) >= 0)
    res = _timed(lambda: fc.predict(window), n, warmup=max(200, n // 10))
    if kind == "tft":
        nc = _timed(lambda: fc.predict(window), n, warmup=200, before=fc.clear_cache)
        res["p50_ms_no_cache"], res["p99_ms_no_cache"] = nc["p50_ms"], nc["p99_ms"]
        res["cpu_p50_ms_no_cache"], res["cpu_p99_ms_no_cache"] = nc["cpu_p50_ms"], nc["cpu_p99_ms"]
    res["param_mb"] = _param_mb(module)
    res["n_params"] = int(sum(p.numel() for p in module.parameters()))
    res["state_size"] = fc.params.hidden_size if kind == "tft" else None
    if kind == "deepar":
        res["n_samples"] = fc.n_samples
    res["peak_rss_increase_mb"] = round(_peak_mb() - base, 1)
    if load_s is not None:
        res["load_s"] = round(load_s, 3)  # models.load_default: read, verify, build the engine
        res["horizon"], res["context_length"], res["past_real"] = h, k, list(schema.past_real)
    return res


def _pf(name: str, n: int) -> dict:
    import warnings

    warnings.filterwarnings("ignore")
    import logging

    logging.disable(logging.WARNING)
    import numpy as np
    import pandas as pd
    import torch
    from pytorch_forecasting import TemporalFusionTransformer, TimeSeriesDataSet
    from pytorch_forecasting.metrics import QuantileLoss

    from models.api import QUANTILES

    rng = np.random.default_rng(0)
    rows = []
    for s in range(8):
        y = np.cumsum(rng.normal(0, 0.3, 40)) - 3
        for t in range(40):
            rows.append(
                {
                    "series": str(s),
                    "time_idx": t,
                    "y": float(y[t]),
                    "cte_est": float(y[t] + rng.normal()),
                    "he_est": float(rng.normal()),
                    "period": str(s % 3),
                    "cloud": str(s % 4),
                    "start_cte": float(s),
                    "start_he": float(-s),
                }
            )
    df = pd.DataFrame(rows)
    ds = TimeSeriesDataSet(
        df,
        time_idx="time_idx",
        target="y",
        group_ids=["series"],
        max_encoder_length=K,
        min_encoder_length=K,
        max_prediction_length=H,
        min_prediction_length=H,
        static_categoricals=["period", "cloud"],
        static_reals=["start_cte", "start_he"],
        time_varying_unknown_reals=["y", "cte_est", "he_est"],
        add_relative_time_idx=True,
    )
    base = _rss_mb()
    model = TemporalFusionTransformer.from_dataset(
        ds,
        hidden_size=160,
        attention_head_size=4,
        dropout=0.1,
        hidden_continuous_size=160,
        loss=QuantileLoss(quantiles=list(QUANTILES)),
    )
    model.eval()
    one = df[df.series == "0"].iloc[-(K + H) :]
    if name == "pytorch_forecasting_tft":
        kwargs = {
            "accelerator": "cpu",
            "logger": False,
            "enable_progress_bar": False,
            "enable_model_summary": False,
        }

        def call():
            return model.predict(one, mode="quantiles", trainer_kwargs=kwargs)

        out = call()
        assert tuple(out.shape) == (1, H, len(QUANTILES)), out.shape
        res = _timed(call, n, warmup=5)
    else:
        pred_ds = TimeSeriesDataSet.from_dataset(ds, one, predict=True)
        x, _ = next(iter(pred_ds.to_dataloader(batch_size=1, train=False)))

        def call():
            with torch.inference_mode():
                return model(x)

        assert tuple(call()["prediction"].shape) == (1, H, len(QUANTILES))
        res = _timed(call, n, warmup=50)
    res["param_mb"] = _param_mb(model)
    res["n_params"] = int(sum(p.numel() for p in model.parameters()))
    res["peak_rss_increase_mb"] = round(_peak_mb() - base, 1)
    return res


def _worker(name: str, n: int) -> dict:
    _one_thread()
    return _ours(name, n) if name in OURS + SHIPPED else _pf(name, n)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    ap.add_argument("--n", type=int, default=5000, help="timed calls per model (ours)")
    ap.add_argument(
        "--n-pf-predict", type=int, default=40, help="timed pytorch-forecasting predicts"
    )
    ap.add_argument(
        "--models", default=",".join(OURS + SHIPPED + PF), help="comma-separated subset"
    )
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        sys.stdout.write(json.dumps(_worker(args.worker, args.n)) + "\n")
        return 0
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    out: dict = {}
    for name in args.models.split(","):
        n = args.n_pf_predict if name == "pytorch_forecasting_tft" else args.n
        cmd = [sys.executable, "-m", "bench.latency", "--worker", name, "--n", str(n)]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
        if proc.returncode != 0:
            tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
            out[name] = {"error": tail[:300]}
            continue
        out[name] = json.loads(proc.stdout.strip().splitlines()[-1])
    tft, pf, pff = out.get("tft", {}), out.get("pytorch_forecasting_tft", {}), out.get(PF[0], {})
    if "p50_ms" in tft and "p50_ms" in pf:
        out["tft"]["speedup_vs_pf_predict_p50"] = round(pf["p50_ms"] / tft["p50_ms"], 1)
    if "p50_ms" in tft and "p50_ms" in pff:
        out["tft"]["speedup_vs_pf_forward_p50"] = round(pff["p50_ms"] / tft["p50_ms"], 1)
        if "p50_ms_no_cache" in tft:
            out["tft"]["speedup_vs_pf_forward_p50_no_cache"] = round(
                pff["p50_ms"] / tft["p50_ms_no_cache"], 1
            )
    out["_env"] = {"threads": 1, "cpu_count": os.cpu_count(), "load_avg_1m": os.getloadavg()[0]}
    sys.stdout.write(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
