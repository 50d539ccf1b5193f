"""Scenario sampling: Latin hypercube over (period of day, cloud cover, start cte, start he).

Each of the four dimensions is one LHS column in [0, 1) (scipy.stats.qmc, seeded): the
categorical ones are the equal-width bins of their column (so each category receives within one
of N/levels scenarios), the continuous ones are scaled to their ranges. With N scenarios every
one of the N equal strata of every dimension holds exactly one sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import qmc

from companion.scenario import CloudCover, PeriodOfDay, Scenario
from sim.errors import SimError

DEFAULT_SCENARIOS = 1996


@dataclass(frozen=True)
class ScenarioSpace:
    """Ranges of the continuous scenario dimensions."""

    start_cte_m: tuple[float, float] = (-8.0, 8.0)
    start_he_deg: tuple[float, float] = (-10.0, 10.0)


def lhs_unit(n: int, seed: int) -> np.ndarray:
    """The raw (n, 4) Latin hypercube sample in [0, 1): columns period, cloud, cte, he."""
    if n < 1:
        raise SimError(f"number of scenarios = {n}: expected >= 1")
    return qmc.LatinHypercube(d=4, rng=np.random.default_rng(seed)).random(n)


def sample_scenarios(
    n: int = DEFAULT_SCENARIOS, seed: int = 0, space: ScenarioSpace | None = None
) -> list[Scenario]:
    """``n`` scenarios by Latin hypercube sampling, deterministic for ``seed``."""
    space = space or ScenarioSpace()
    u = lhs_unit(n, seed)
    n_p, n_c = len(PeriodOfDay), len(CloudCover)
    period = np.minimum((u[:, 0] * n_p).astype(int), n_p - 1)
    cloud = np.minimum((u[:, 1] * n_c).astype(int), n_c - 1)
    c0, c1 = space.start_cte_m
    h0, h1 = space.start_he_deg
    cte = c0 + (c1 - c0) * u[:, 2]
    he = h0 + (h1 - h0) * u[:, 3]
    return [
        Scenario(PeriodOfDay(int(p)), CloudCover(int(c)), float(x), math.radians(float(h)))
        for p, c, x, h in zip(period, cloud, cte, he, strict=True)
    ]
