"""The ADS behind the autopilot emulator: its CLI options and the world it drives.

`companion sim --conn udpout:127.0.0.1:14550 --case ads --weather fog --intensity 90
[--start-frac F] [--seed S] --profile ardupilot-rover`: the emulated Rover drives the lake
circuit (geometry.LAKE_CIRCUIT) with the Dave-2-like steering estimator in that weather; the
estimator's output goes out as one NAMED_VALUE_FLOAT ``ADS_SA`` (degrees, > 0 left) per frame.
Rover HOLD brakes the car to a stop (steering centred), as in the taxiing case.
"""

from __future__ import annotations

import argparse

from companion.ads_config import STEER_NAME
from companion.scenario import Weather
from mavlink_io.decode import EstimatorMapping
from sim.ads.scenarios import AdsScenario


def add_ads_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("lane-keeping ADS (--case ads)")
    g.add_argument(
        "--case",
        choices=("act", "ads"),
        default="act",
        help="act: the taxiing aircraft (default); ads: the lane-keeping car on the circuit",
    )
    g.add_argument(
        "--weather", choices=[w.name.lower() for w in Weather], default="fog", help="ads: (fog)"
    )
    g.add_argument("--intensity", type=float, default=90.0, help="ads: weather intensity, %% (90)")
    g.add_argument(
        "--start-frac", type=float, default=0.0, help="ads: start position, fraction of the lap"
    )


def ads_from_args(args) -> tuple[AdsScenario | None, EstimatorMapping]:
    """(the ADS scenario or None, the estimator mapping) for the emulator's namespace."""
    from sim.errors import SimError

    if getattr(args, "case", "act") != "ads":
        return None, EstimatorMapping()
    if not 0.0 <= args.intensity <= 100.0:
        raise SimError(f"--intensity {args.intensity}: expected 0..100 %")
    if not 0.0 <= args.start_frac < 1.0:
        raise SimError(f"--start-frac {args.start_frac}: expected in [0, 1)")
    w = Weather[args.weather.upper()]
    scenario = AdsScenario(w, 0.0 if w is Weather.CLEAR else args.intensity, args.start_frac)
    return scenario, EstimatorMapping(steer_name=STEER_NAME)


def make_world(scenario, seed: int, taxi_config=None):
    """The emulator's world: an AdsWorld on the lake circuit for an AdsScenario, else the
    taxiing world (N = 1, vehicle index 0, as the emulator and the closed loop build it)."""
    if isinstance(scenario, AdsScenario):
        from geometry import LAKE_CIRCUIT
        from sim.ads.world import AdsWorld

        return AdsWorld([scenario], LAKE_CIRCUIT, seed, indices=[0])
    from sim.world import TaxiWorld

    return TaxiWorld([scenario], seed=seed, indices=[0], config=taxi_config)


def departures(world) -> int:
    """Times vehicle 0 left the track and was reset (ADS); 0 for the taxiing world."""
    from sim.ads.world import AdsWorld

    return int(world.resets[0]) if isinstance(world, AdsWorld) else 0


def off_road(world) -> bool:
    """ADS: vehicle 0 is completely off the road now (|cte| beyond the edge by half the car:
    the lane departure the simulator resets 1 s later), or has been reset; False for taxiing."""
    from sim.ads.world import AdsWorld

    if not isinstance(world, AdsWorld):
        return False
    return bool(world.resets[0] > 0 or abs(float(world.cte_m[0])) > world.off_track_m)
