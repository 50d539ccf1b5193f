"""`companion demo --case ads`: the lane-keeping car in heavy fog on the lake circuit.

The emulator (``python -m sim.emulator --case ads``) drives the car with the Dave-2-like steering
estimator degraded by the weather; the monitor is the live one with the built-in ADS config
(companion/ads_config.py = configs/ads.yaml). Default seed :data:`DEMO_ADS_SEED`: in fog at
90 % the estimator loses the road and the car leaves it ~35 s into the lap (~4 s after
it first crosses |cte| = 5 m); the monitor warns and Rover HOLD stops the car on the road.
The counterfactual is the same world offline without any action (sim/ads/world.py is
deterministic per seed).
"""

from __future__ import annotations

import math

from companion.scenario import Weather

DEMO_ADS_SEED = 6


def ads_emulator_args(weather: str, intensity_pct: float) -> tuple[str, ...]:
    return ("--case", "ads", "--weather", weather, "--intensity", str(intensity_pct))


def counterfactual_ads(seed: int, weather: str, intensity_pct: float, max_s: float = 400.0):
    """The ADS world with no action until the lap is done or the car first leaves the road
    (completely off it: sim.ads.emulation.off_road)."""
    from geometry import LAKE_CIRCUIT
    from harness.demo import Counterfactual
    from sim.ads.emulation import off_road
    from sim.ads.scenarios import AdsScenario
    from sim.ads.world import AdsWorld

    w = Weather[weather.upper()]
    sc = AdsScenario(w, 0.0 if w is Weather.CLEAR else intensity_pct)
    world = AdsWorld([sc], LAKE_CIRCUIT, seed, indices=[0])
    fc = fh = dep = None
    ts, cs, hs = [0.0], [float(world.cte_m[0])], [math.degrees(float(world.he_rad[0]))]
    while not world.done[0] and world.t_s < max_s:
        world.step()
        c, h = float(world.cte_m[0]), math.degrees(float(world.he_rad[0]))
        if fc is None and abs(c) >= 5.0:
            fc = world.t_s
        if fh is None and abs(h) >= 5.0:
            fh = world.t_s
        ts.append(world.t_s)
        cs.append(c)
        hs.append(h)
        if off_road(world):
            dep = world.t_s
            break
    # The ADS has one requirement (cte): its he is not a violation there.
    return Counterfactual(fc, None, tuple(ts), tuple(cs), tuple(hs), first_departure_s=dep)
