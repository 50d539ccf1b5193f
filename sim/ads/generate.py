"""ADS dataset generation: one-lap runs on the circuit, then the study's preprocessing.

1. Simulate the runs together (:class:`sim.ads.world.AdsWorld`), recording every car at 1 s.
2. Split each run at its resets (the car left the track and was put back at the next
   waypoint): the series are discontinuous there.
3. Drop the pieces shorter than ``min_episode_s`` (15 s: too short to train and test on).
4. Chunk the longer ones into ``floor(n / chunk_s)`` consecutive episodes of as equal a length
   as possible (each at least ``chunk_s`` = 15 s), "to make the size of the episodes more
   uniform" (the study's words; its chunk length is not given, this is our reading).

Each episode's ``start_cte_m`` is the cte of its first step (the study's third scenario
parameter). The output is a ``models.dataset.Dataset`` of case ``ads``. Deterministic for a
seed: every car draws from ``(seed, run index)`` only.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from geometry import LAKE_CIRCUIT, Track
from models.dataset import CTE_THRESHOLD_M, Dataset
from sim.ads.scenarios import AdsScenario, lhs_design, study_design
from sim.ads.world import AdsConfig, AdsWorld
from sim.errors import SimError

SAMPLE_PERIOD_S = 1.0
MIN_EPISODE_S = 15.0
CHUNK_S = 15.0
MAX_RUN_S = 1200.0
GENERATOR_VERSION = "sim.ads.generate/1"

_RECORDED = (
    "t_s",
    "sa_est",
    "sa_ideal",
    "cte",
    "he",
    "along",
    "curvature",
    "speed",
    "e",
    "n",
    "heading",
    "reset",
)


def simulate_runs(
    scenarios: Sequence[AdsScenario],
    track: Track,
    seed: int,
    config: AdsConfig,
    indices: Sequence[int] | None = None,
) -> list[dict[str, np.ndarray]]:
    """Per run, its 1 s samples: ``_RECORDED`` -> 1-D arrays. ``reset[j]`` is True when the
    car was reset between samples j-1 and j (sample j is on the road again)."""
    every = round(SAMPLE_PERIOD_S / config.dt_s)
    idx = np.arange(len(scenarios)) if indices is None else np.asarray(indices)
    w = AdsWorld(scenarios, track, seed, config, idx)
    rows, alive = [], []
    reset_since = np.zeros(w.n, bool)
    while True:
        if w.step_count % every == 0:
            alive.append(~w.done)
            rows.append(
                np.stack(
                    [
                        np.full(w.n, w.t_s),
                        w.sa_est_rad,
                        w.sa_ideal_rad,
                        w.cte_m,
                        w.he_rad,
                        w.along_m,
                        w.curvature_1pm,
                        w.speed_mps,
                        w.e,
                        w.n_m,
                        w.heading_rad,
                        reset_since.astype(float),
                    ]
                )
            )
            reset_since[:] = False
        if w.done.all():
            break
        if w.t_s >= MAX_RUN_S:
            raise SimError(f"runs did not finish a lap within {MAX_RUN_S} s")
        w.step()
        reset_since |= w.reset_now
    data = np.stack(rows)  # (T, R, N)
    mask = np.stack(alive)
    return [{name: data[mask[:, i], k, i] for k, name in enumerate(_RECORDED)} for i in range(w.n)]


def split_run(n_rows: int, reset: np.ndarray, min_rows: int, chunk_rows: int) -> list[slice]:
    """The study's preprocessing of one run of ``n_rows`` samples (module docstring)."""
    cuts = [0, *np.flatnonzero(reset[1:n_rows]) + 1, n_rows]
    out = []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        n = b - a
        if n < min_rows:
            continue
        m = max(1, n // chunk_rows)
        edges = [a + (n * j) // m for j in range(m + 1)]
        out += [slice(edges[j], edges[j + 1]) for j in range(m)]
    return out


def runs_to_dataset(
    scenarios: Sequence[AdsScenario],
    runs: Sequence[dict[str, np.ndarray]],
    seed: int,
    track: Track,
    config: AdsConfig,
    design: str,
) -> Dataset:
    """Episodes of every run (the study's preprocessing) as a case-``ads`` Dataset."""
    min_rows = int(round(MIN_EPISODE_S / SAMPLE_PERIOD_S))
    chunk_rows = int(round(CHUNK_S / SAMPLE_PERIOD_S))
    pieces = []
    for r, (sc, run) in enumerate(zip(scenarios, runs, strict=True)):
        for sl in split_run(len(run["t_s"]), run["reset"].astype(bool), min_rows, chunk_rows):
            pieces.append((r, sc, {k: v[sl] for k, v in run.items()}))
    if not pieces:
        raise SimError("no episode of at least 15 s in any run")
    lens = np.array([len(p[2]["t_s"]) for p in pieces])
    rep = lambda vals, dtype: np.repeat(np.asarray(vals), lens).astype(dtype)  # noqa: E731
    cat = lambda key: np.concatenate([p[2][key] for p in pieces])  # noqa: E731
    cte = cat("cte")
    lat, lon = track.frame.from_enu(cat("e"), cat("n"))
    t_rel = np.concatenate([p[2]["t_s"] - p[2]["t_s"][0] for p in pieces])
    cols = {
        "episode": rep(np.arange(len(pieces)), np.int32),
        "t_s": t_rel.astype(np.float64),
        "run": rep([p[0] for p in pieces], np.int32),
        "weather": rep([int(p[1].weather) for p in pieces], np.int8),
        "intensity_pct": rep([p[1].intensity_pct for p in pieces], np.float32),
        "start_cte_m": rep([float(p[2]["cte"][0]) for p in pieces], np.float32),
        "sa_est_deg": np.degrees(cat("sa_est")).astype(np.float32),
        "sa_ideal_deg": np.degrees(cat("sa_ideal")).astype(np.float32),
        "cte_act_m": cte.astype(np.float32),
        "he_act_deg": np.degrees(cat("he")).astype(np.float32),
        "y_cte_m": (np.abs(cte) - CTE_THRESHOLD_M).astype(np.float32),
        "along_m": cat("along").astype(np.float32),
        "curvature_1pm": cat("curvature").astype(np.float32),
        "lat_deg": np.asarray(lat, np.float64),
        "lon_deg": np.asarray(lon, np.float64),
        "heading_deg": np.degrees(cat("heading")).astype(np.float32),
        "speed_mps": cat("speed").astype(np.float32),
    }
    cfg = dataclasses.asdict(config)
    cfg["steering"]["effects"] = {
        w.name.lower(): dataclasses.asdict(e) for w, e in config.steering.effects.items()
    }
    generator = {
        "version": GENERATOR_VERSION,
        "design": design,
        "runs": len(runs),
        "resets": int(sum(int(r["reset"].sum()) for r in runs)),
        "run_seconds": float(sum(float(r["t_s"][-1]) for r in runs)),
        "track": track.name,
        "config": cfg,
    }
    return Dataset(cols, SAMPLE_PERIOD_S, seed, track.name, generator, case="ads")


def generate_ads_dataset(
    design: str = "study",
    runs: int | None = None,
    seed: int = 0,
    track: Track | None = None,
    config: AdsConfig | None = None,
) -> Dataset:
    """``design`` "study" (the 31 runs; ``runs`` must be None or 31) or "lhs" (``runs``
    Latin-hypercube scenarios). Runs are simulated together in this process."""
    if design == "study":
        if runs not in (None, 31):
            raise SimError(f"--runs {runs}: the study's design has 31 runs (use --design lhs)")
        scenarios = study_design()
    elif design == "lhs":
        scenarios = lhs_design(runs if runs is not None else 300, seed)
    else:
        raise SimError(f"--design {design!r}: expected 'study' or 'lhs'")
    track = track or LAKE_CIRCUIT
    config = config or AdsConfig()
    res = simulate_runs(scenarios, track, seed, config)
    return runs_to_dataset(scenarios, res, seed, track, config, design)


def episode_duration_s(n_rows: int) -> float:
    """Seconds an episode of ``n_rows`` 1 s samples spans (first to last sample)."""
    return (n_rows - 1) * SAMPLE_PERIOD_S if n_rows else math.nan
