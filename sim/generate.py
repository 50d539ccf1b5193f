"""Dataset generation: run the scenarios through :class:`sim.world.TaxiWorld`, record at 1 s.

Episodes are split into fixed chunks of ``CHUNK`` consecutive scenarios (independent of the
worker count) and the chunks are simulated in a process pool, each chunk vectorised over its
episodes. Every vehicle draws randomness from ``(seed, episode index)`` only, and chunking does
not depend on ``workers``: the output file is byte-identical for a seed whatever ``workers`` is.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from companion.scenario import Scenario
from geometry import KMWH_04, Runway
from models.dataset import CTE_THRESHOLD_M, HE_THRESHOLD_DEG, Dataset
from sim.errors import SimError
from sim.scenarios import DEFAULT_SCENARIOS, sample_scenarios
from sim.world import TaxiWorld, WorldConfig

CHUNK = 128
SAMPLE_PERIOD_S = 1.0
MAX_EPISODE_S = 1200.0
GENERATOR_VERSION = "sim.generate/1"

# Per-step quantities recorded by simulate_chunk, in order.
_RECORDED = ("t_s", "cte_est_m", "he_est_rad", "cte_m", "he_rad", "along_m", "speed_mps")


def simulate_chunk(
    scenarios: Sequence[Scenario],
    indices: Sequence[int],
    seed: int,
    config: WorldConfig,
    sample_period_s: float = SAMPLE_PERIOD_S,
) -> list[dict[str, np.ndarray]]:
    """Simulate ``scenarios`` together; per episode, its samples every ``sample_period_s``.

    Returns one dict per scenario mapping the names of ``_RECORDED`` to 1-D arrays (rows while
    the episode runs, the first at t = 0).
    """
    ratio = sample_period_s / config.dt_s
    if abs(ratio - round(ratio)) > 1e-9:
        raise SimError(f"sample period {sample_period_s} s is not a multiple of dt {config.dt_s} s")
    every = round(ratio)
    world = TaxiWorld(scenarios, KMWH_04, seed, config, np.asarray(indices))
    rows: list[np.ndarray] = []
    alive: list[np.ndarray] = []
    while True:
        if world.step_count % every == 0:
            alive.append(~world.done)
            rows.append(
                np.stack(
                    [
                        np.full(world.n, world.t_s),
                        world.cte_est_m,
                        world.he_est_rad,
                        world.cte_m,
                        world.he_rad,
                        world.along_m,
                        world.speed_mps,
                    ]
                )
            )
        if world.done.all():
            break
        if world.t_s >= MAX_EPISODE_S:
            raise SimError(f"episodes did not finish within {MAX_EPISODE_S} s")
        world.step()
    data = np.stack(rows)  # (T, len(_RECORDED), N)
    mask = np.stack(alive)  # (T, N)
    out = []
    for i in range(world.n):
        m = mask[:, i]
        out.append({name: data[m, k, i] for k, name in enumerate(_RECORDED)})
    return out


def _chunk_job(args: tuple) -> list[dict[str, np.ndarray]]:
    return simulate_chunk(*args)


def episodes_to_dataset(
    scenarios: Sequence[Scenario],
    episodes: Sequence[dict[str, np.ndarray]],
    seed: int,
    runway: Runway,
    config: WorldConfig,
) -> Dataset:
    """Assemble per-episode samples into a schema-v1 :class:`Dataset`."""
    lens = np.array([len(e["t_s"]) for e in episodes])
    rep = lambda vals, dtype: np.repeat(np.asarray(vals), lens).astype(dtype)  # noqa: E731
    cat = lambda key: np.concatenate([e[key] for e in episodes])  # noqa: E731
    cte_act = cat("cte_m")
    he_act_deg = np.degrees(cat("he_rad"))
    lat, lon = runway.from_runway(cat("along_m"), cte_act)
    cols = {
        "episode": rep(np.arange(len(episodes)), np.int32),
        "t_s": cat("t_s").astype(np.float64),
        "period": rep([int(s.period) for s in scenarios], np.int8),
        "cloud": rep([int(s.cloud) for s in scenarios], np.int8),
        "start_cte_m": rep([s.start_cte_m for s in scenarios], np.float32),
        "start_he_deg": rep([math.degrees(s.start_he_rad) for s in scenarios], np.float32),
        "cte_est_m": cat("cte_est_m").astype(np.float32),
        "he_est_deg": np.degrees(cat("he_est_rad")).astype(np.float32),
        "cte_act_m": cte_act.astype(np.float32),
        "he_act_deg": he_act_deg.astype(np.float32),
        "y_cte_m": (np.abs(cte_act) - CTE_THRESHOLD_M).astype(np.float32),
        "y_he_deg": (np.abs(he_act_deg) - HE_THRESHOLD_DEG).astype(np.float32),
        "lat_deg": np.asarray(lat, dtype=np.float64),
        "lon_deg": np.asarray(lon, dtype=np.float64),
        "heading_deg": np.degrees(runway.heading_from_error(cat("he_rad"))).astype(np.float32),
        "speed_mps": cat("speed_mps").astype(np.float32),
    }
    generator = {
        "version": GENERATOR_VERSION,
        "scenarios": len(episodes),
        "config": dataclasses.asdict(config),
    }
    return Dataset(cols, SAMPLE_PERIOD_S, seed, runway.name, generator)


def generate_dataset(
    n_scenarios: int = DEFAULT_SCENARIOS,
    seed: int = 0,
    workers: int | None = None,
    config: WorldConfig | None = None,
    progress: bool = True,
    chunk_size: int = CHUNK,
) -> Dataset:
    """Sample ``n_scenarios`` LHS scenarios and simulate them; deterministic for ``seed``.

    ``workers``: processes (default: all CPUs); 1 runs in this process. ``chunk_size``: episodes
    simulated together; part of the output's identity (keep the default for comparable files).
    """
    if n_scenarios < 1:
        raise SimError(f"--scenarios {n_scenarios}: expected a positive number")
    if workers is not None and workers < 1:
        raise SimError(f"--workers {workers}: expected a positive number")
    config = config or WorldConfig()
    scenarios = sample_scenarios(n_scenarios, seed)
    jobs = [
        (
            scenarios[a : a + chunk_size],
            list(range(a, min(a + chunk_size, n_scenarios))),
            seed,
            config,
        )
        for a in range(0, n_scenarios, chunk_size)
    ]
    workers = min(workers or os.cpu_count() or 1, len(jobs))
    from tqdm import tqdm

    bar = tqdm(total=n_scenarios, unit="ep", desc="simulating", disable=not progress)
    episodes: list[dict[str, np.ndarray]] = []
    try:
        if workers == 1:
            for job in jobs:
                episodes.extend(_chunk_job(job))
                bar.update(len(job[1]))
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                for job, res in zip(jobs, pool.map(_chunk_job, jobs), strict=True):
                    episodes.extend(res)
                    bar.update(len(job[1]))
    finally:
        bar.close()
    return episodes_to_dataset(scenarios, episodes, seed, KMWH_04, config)
