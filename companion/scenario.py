"""The static scenario covariates shared by the simulator, the datasets, the models and the
monitor's episode tracker: for the taxiing aircraft (ACT) period of day, cloud cover, start
cte, start he; for the lane-keeping car (ADS) weather, its intensity and start cte."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class PeriodOfDay(IntEnum):
    """Period of day; the integer value is the categorical code models embed."""

    MORNING = 0
    AFTERNOON = 1
    NIGHT = 2


class CloudCover(IntEnum):
    """Cloud cover; the integer value is the categorical code models embed."""

    NONE = 0
    LOW = 1
    MODERATE = 2
    HIGH = 3


@dataclass(frozen=True)
class Scenario:
    """One taxi run's static description. Angles in radians (SI inside)."""

    period: PeriodOfDay
    cloud: CloudCover
    start_cte_m: float
    start_he_rad: float


class Weather(IntEnum):
    """ADS weather condition (the Udacity simulator's); the value is the categorical code."""

    CLEAR = 0
    FOG = 1
    RAIN = 2
    SNOW = 3
