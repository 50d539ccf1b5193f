"""The monitor's built-in configuration for the lane-keeping ADS (the study's second case study):
the same as configs/ads.yaml (tests/unit/test_ads_monitor.py checks they agree), for
`companion demo --case ads` and the benchmarks, which must not depend on the repository's
configs/ folder being beside the installed package.

The car on the lake circuit (geometry.LAKE_CIRCUIT); one requirement, |cte| < 5 m, forecast by
the shipped ``default:ads`` TFT from the steering-angle estimate ``ADS_SA`` (NAMED_VALUE_FLOAT,
degrees) and the weather; Rover HOLD as the action.
"""

from __future__ import annotations

from companion.config import (
    ActionConfig,
    AutopilotProfile,
    FusionConfig,
    MavlinkConfig,
    MonitorConfig,
    RequirementConfig,
    ScenarioConfig,
    StopAction,
)
from companion.decisions import Requirement
from companion.scenario import Weather
from geometry import LAKE_CIRCUIT

STEER_NAME = "ADS_SA"


def ads_config(weather: Weather = Weather.FOG, intensity_pct: float = 90.0) -> MonitorConfig:
    """configs/ads.yaml, with the scenario's weather and intensity."""
    from mavlink_io.decode import EstimatorMapping

    return MonitorConfig(
        runway=LAKE_CIRCUIT,
        cte=RequirementConfig(Requirement.CTE, model="default:ads"),
        he=RequirementConfig(Requirement.HE, enabled=False, model="default:he", intervene=False),
        action=ActionConfig(AutopilotProfile.ARDUPILOT_ROVER, StopAction.HOLD),
        scenario=ScenarioConfig(weather=weather, intensity_pct=intensity_pct),
        mavlink=MavlinkConfig(estimator=EstimatorMapping(steer_name=STEER_NAME)),
        # the car's lateral dynamics (configs/ads.yaml says why)
        fusion=FusionConfig(lateral_accel_sigma_mps2=3.0, yaw_accel_sigma_degps2=30.0),
    )
