"""How ArduPilot's vehicles stop once the throttle is cut: the coasts the emulator reproduces.

Measured in SITL by ``python -m bench.sitl_calibrate --json`` (ArduRover / ArduPlane 4.8.0-dev,
straight at 3-6 m/s, then the action; docs/SITL.md has the table): the speed decays
exponentially after a short dead time, it does not brake. The world (sim/world.py) integrates

    v' = accel_cmd                      for dead_s after the stop began (the mode switch)
    v' = -(v + rest_mps) / tau_s        afterwards: at rest (0) at dead + tau ln(1 + v0 / rest)

with the steering centred. ``rest_mps`` (0.01) makes the coast end (v = 0) instead of approaching
0 forever, small enough to keep the time to 0.1 m/s (SITL's "at rest") within 5 % of the pure
exponential. Per (autopilot profile, action):

- ardupilot-rover HOLD: tau 1.90 s, dead 0.20 s (stops in 6.8-8.1 s, 6.2-12.1 m from 3-6 m/s);
- ardupilot-rover disarm: tau 1.90 s, dead 0.08 s (the motors stop one loop sooner than HOLD);
- ardupilot-plane disarm (only when forced: ArduPlane answers an unforced disarm FAILED at
  3-6 m/s, it thinks it is flying; :data:`REFUSES_DISARM_ABOVE_MPS`): tau 2.95 s (ground
  friction of ``plane-steering``), dead 0.12 s; the pilot closing the throttle in MANUAL: the
  same coast, dead 0.25 s.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Coast:
    """A throttle-cut stop: dead time, speed time constant, rest speed (s, s, m/s)."""

    tau_s: float = 1.90
    dead_s: float = 0.20
    rest_mps: float = 0.01


COASTS: dict[tuple[str, str], Coast] = {
    ("ardupilot-rover", "hold"): Coast(1.90, 0.20),
    ("ardupilot-rover", "disarm"): Coast(1.90, 0.08),
    ("ardupilot-plane", "disarm"): Coast(2.95, 0.12),
    ("ardupilot-plane", "manual"): Coast(2.95, 0.25),  # the pilot closes the throttle
    ("px4", "hold"): Coast(1.90, 0.20),  # not measured (no PX4 SITL here): the rover's
    ("px4", "disarm"): Coast(1.90, 0.08),
}


# Above this ground speed the autopilot refuses an unforced disarm (MAV_RESULT_FAILED).
REFUSES_DISARM_ABOVE_MPS: dict[str, float] = {"ardupilot-plane": 0.5}


def coast_for(profile: str, action: str) -> Coast:
    """The measured coast of ``profile`` (e.g. "ardupilot-rover") after ``action``."""
    return COASTS.get((profile, action), Coast())


def stop_accel(
    t_s: float,
    brake: np.ndarray,
    began_s: np.ndarray,
    coasts: Sequence[Coast],
    speed_mps: np.ndarray,
    accel_cmd_mps2: np.ndarray,
) -> np.ndarray:
    """Each vehicle's longitudinal acceleration this step (m/s^2): ``accel_cmd_mps2`` (the
    throttle) unless ``brake`` says it is stopping, then its coast (``coasts[i]``) once the dead
    time has passed. ``began_s`` (NaN: not stopping) is updated in place: when each stop began.
    The one stop law of every world (sim/world.py, sim/ads/world.py)."""
    if not brake.any():
        began_s[:] = np.nan
        return accel_cmd_mps2
    began_s[brake & np.isnan(began_s)] = t_s
    began_s[~brake] = np.nan
    tau = np.array([c.tau_s for c in coasts])
    dead = np.array([c.dead_s for c in coasts])
    rest = np.array([c.rest_mps for c in coasts])
    coasting = brake & (t_s - np.nan_to_num(began_s) >= dead - 1e-9)
    return np.where(coasting, -(speed_mps + rest) / tau, accel_cmd_mps2)
