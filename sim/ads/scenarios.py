"""ADS scenarios: weather, its intensity, where on the lap the run starts.

``study_design()`` is the study's: 31 one-lap runs, 1 clear + 10 fog + 10 rain + 10 snow at
intensities 10 %, 20 %, ..., 100 %, all starting at the circuit's start line.
``lhs_design(n, seed)`` is a Latin hypercube over (weather, intensity, start position) for
training sets larger than the study's: weather strata in equal shares (clear included),
intensity in [10, 100] % (0 for clear) rounded to the study's 10 % steps, the start anywhere on
the lap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.scenario import Weather
from sim.errors import SimError


@dataclass(frozen=True)
class AdsScenario:
    """One run's static description. ``start_frac``: start position as a fraction of the lap."""

    weather: Weather
    intensity_pct: float
    start_frac: float = 0.0


def study_design() -> list[AdsScenario]:
    """1 clear + 10 fog + 10 rain + 10 snow, intensity 10..100 % (the study's 31 runs)."""
    out = [AdsScenario(Weather.CLEAR, 0.0)]
    for w in (Weather.FOG, Weather.RAIN, Weather.SNOW):
        out += [AdsScenario(w, float(p)) for p in range(10, 101, 10)]
    return out


def lhs_design(n: int, seed: int) -> list[AdsScenario]:
    """``n`` Latin-hypercube scenarios (module docstring); deterministic for ``seed``."""
    if n < 1:
        raise SimError(f"--runs {n}: expected a positive number")
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0xAD5,)))
    cols = []
    for _ in range(3):
        u = (rng.permutation(n) + rng.random(n)) / n
        cols.append(u)
    weather = np.minimum((cols[0] * 4).astype(int), 3)
    intensity = np.round((10.0 + 90.0 * cols[1]) / 10.0) * 10.0
    return [
        AdsScenario(Weather(int(w)), 0.0 if w == Weather.CLEAR else float(i), float(np.round(s, 4)))
        for w, i, s in zip(weather, intensity, cols[2], strict=True)
    ]
