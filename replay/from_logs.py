"""``companion dataset from-logs LOG [LOG ...] --out PATH [--config monitor.yaml]``.

Flight logs that carry the learned component's outputs become a training dataset of the
simulator's schema (``models.dataset``, schema v1), so users can train on their own runs.

How each log is read: its samples go through the monitor core exactly as in a replay (same
decoder, fusion and episode tracker, requirements switched off so no model is needed). The
rows are what the live monitor's window builder sees at each control cycle of a taxi run:

- ``cte_act_m``, ``he_act_deg`` and the metrics ``y_*``: the FUSED state (the filtered GPS/INS
  position and heading in the runway frame), i.e. the signal the monitor forecasts live;
- ``cte_est_m``, ``he_est_deg``: the estimator output the cycle used;
- ``lat_deg``/``lon_deg``/``heading_deg``/``speed_mps``: the fused state mapped back to WGS84;
- static covariates from the episode tracker at run start (period from UTC and sun elevation,
  cloud cover from the config, start cte/he from the first fused values).

Rows are resampled to ``dt_s`` = 1 s by linear interpolation on a grid from the run's first
row (as the window builder does). One episode per taxi run; a run with a dropout longer than
``2 dt`` is split there (interpolating across it would invent data). Runs shorter than
``MIN_ROWS`` rows are dropped.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from companion.config import MonitorConfig, default_config, load_config
from mavlink_io.samples import EstimatorOutput
from replay.errors import ReplayError

DT_S = 1.0
MIN_ROWS = 2
GENERATOR_VERSION = "replay.from_logs/1"


def _no_requirements(cfg: MonitorConfig) -> MonitorConfig:
    return dataclasses.replace(
        cfg,
        cte=dataclasses.replace(cfg.cte, enabled=False),
        he=dataclasses.replace(cfg.he, enabled=False),
    )


def log_runs(path: str | Path, cfg: MonitorConfig) -> list[dict]:
    """Control-cycle rows of each taxi run in one log: list of {scenario, t_ns, cte, he_deg,
    cte_est, he_est_deg, along, speed} (arrays), one entry per run (split at dropouts)."""
    from replay.driver import drive, make_core
    from replay.sources import make_source

    core_cfg = _no_requirements(cfg)
    core = make_core(core_cfg, {})
    est: dict[int, tuple[float, float]] = {}

    def on_sample(s) -> None:
        if isinstance(s, EstimatorOutput):
            est[s.t_ns] = (s.cte_m, math.degrees(s.he_rad))

    src = make_source(path, cfg.mavlink.estimator)
    cycles = drive(core, src.samples(), on_sample)
    timeout_ns = int(cfg.health.estimator_timeout_s * 1e9)
    gap_ns = int(2 * DT_S * 1e9)
    runs: list[dict] = []
    cur: dict | None = None
    last_key = None
    for c in cycles:
        ep, f = c.episode, c.fused
        e = est.get(c.estimator_t_ns) if c.estimator_t_ns is not None else None
        ok = (
            ep.active
            and ep.scenario is not None
            and f.valid
            and e is not None
            and c.t_ns - c.estimator_t_ns <= timeout_ns
            and all(math.isfinite(v) for v in (f.cte_m, f.he_rad, f.along_m, f.speed_mps, *e))
        )
        if not ok:
            continue
        key = ep.index
        if cur is None or key != last_key or c.t_ns - cur["t_ns"][-1] > gap_ns:
            cur = {
                k: [] for k in ("t_ns", "cte", "he_deg", "cte_est", "he_est_deg", "along", "speed")
            }
            cur["scenario"] = ep.scenario
            runs.append(cur)
            last_key = key
        if cur["t_ns"] and c.t_ns <= cur["t_ns"][-1]:
            continue  # a health cycle at the same instant: one row per time
        cur["t_ns"].append(c.t_ns)
        cur["cte"].append(f.cte_m)
        cur["he_deg"].append(math.degrees(f.he_rad))
        cur["cte_est"].append(e[0])
        cur["he_est_deg"].append(e[1])
        cur["along"].append(f.along_m)
        cur["speed"].append(f.speed_mps)
    return runs


def _resample(run: dict) -> dict[str, np.ndarray]:
    t = (np.asarray(run["t_ns"], np.int64) - run["t_ns"][0]) / 1e9
    grid = np.arange(0.0, t[-1] + 1e-9, DT_S)
    return {
        k: np.interp(grid, t, np.asarray(run[k], float))
        for k in ("cte", "he_deg", "cte_est", "he_est_deg", "along", "speed")
    } | {"t_s": grid}


def dataset_from_logs(paths: Sequence[str | Path], cfg: MonitorConfig):
    """A ``models.dataset.Dataset`` (schema v1, dt 1 s) from the taxi runs of ``paths``."""
    from models.dataset import CTE_THRESHOLD_M, HE_THRESHOLD_DEG, Dataset

    rw = cfg.runway
    eps: list[tuple[object, dict[str, np.ndarray]]] = []
    per_log: dict[str, int] = {}
    for p in paths:
        runs = [r for r in log_runs(p, cfg) if len(r["t_ns"]) >= 1]
        kept = [(r["scenario"], _resample(r)) for r in runs]
        kept = [(s, r) for s, r in kept if len(r["t_s"]) >= MIN_ROWS]
        per_log[str(p)] = len(kept)
        eps += kept
    if not eps:
        raise ReplayError(
            f"no taxi run with estimator outputs found in {len(paths)} log(s) "
            f"(expected motion on runway {rw.name!r} and {cfg.mavlink.estimator or 'ACT_CTE/ACT_HE'} values)"
        )
    lens = np.array([len(r["t_s"]) for _, r in eps])
    rep = lambda vals, dtype: np.repeat(np.asarray(vals), lens).astype(dtype)  # noqa: E731
    cat = lambda key: np.concatenate([r[key] for _, r in eps])  # noqa: E731
    cte, he = cat("cte"), cat("he_deg")
    along = cat("along")
    lat, lon = rw.from_path(along, cte)
    cols = {
        "episode": rep(np.arange(len(eps)), np.int32),
        "t_s": cat("t_s").astype(np.float64),
        "period": rep([int(s.period) for s, _ in eps], np.int8),
        "cloud": rep([int(s.cloud) for s, _ in eps], np.int8),
        "start_cte_m": rep([s.start_cte_m for s, _ in eps], np.float32),
        "start_he_deg": rep([math.degrees(s.start_he_rad) for s, _ in eps], np.float32),
        "cte_est_m": cat("cte_est").astype(np.float32),
        "he_est_deg": cat("he_est_deg").astype(np.float32),
        "cte_act_m": cte.astype(np.float32),
        "he_act_deg": he.astype(np.float32),
        "y_cte_m": (np.abs(cte) - CTE_THRESHOLD_M).astype(np.float32),
        "y_he_deg": (np.abs(he) - HE_THRESHOLD_DEG).astype(np.float32),
        "lat_deg": np.asarray(lat, np.float64),
        "lon_deg": np.asarray(lon, np.float64),
        "heading_deg": np.degrees(rw.heading_from_error(np.radians(he), along)).astype(np.float32),
        "speed_mps": cat("speed").astype(np.float32),
    }
    generator = {
        "version": GENERATOR_VERSION,
        "logs": [str(p) for p in paths],
        "episodes_per_log": per_log,
        "signal": "fused",
    }
    return Dataset(cols, DT_S, None, rw.name, generator)


def run(args) -> int:
    """Handler of ``companion dataset from-logs`` (parser registered in sim/commands.py)."""
    import json

    from models.dataset import save_dataset

    cfg = load_config(args.config) if args.config else default_config()
    ds = dataset_from_logs(args.logs, cfg)
    save_dataset(ds, args.out)
    print(
        json.dumps(
            {
                "out": str(args.out),
                "episodes": ds.n_episodes,
                "rows": int(len(ds.columns["episode"])),
                "dt_s": ds.dt_s,
                "episodes_per_log": ds.generator["episodes_per_log"],
            }
        )
    )
    return 0
