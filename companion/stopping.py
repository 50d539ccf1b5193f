"""How the vehicle stops after the monitor's action, and so how early the action must come.

Pure (no I/O, no clock). An action does not stop the vehicle at once: ArduRover in HOLD coasts
(tau 1.9 s, ~10 m from 5 m/s), ArduPlane rolls on ~15 m after a throttle cut, a pilot who takes
over in MANUAL needs a second to react and more to turn back (measured in ArduPilot SITL:
``python -m bench.sitl_calibrate``, docs/SITL.md). So the intervention rule compares the
forecast's breach time at the intervention quantile with the time the vehicle needs:

    act when  breach_time_s  <=  needed_s = latency_s + equivalent_time_s(v) + period_s + margin_s

- ``breach_time_s``: when the quantile's path first reaches the threshold (y >= 0), linearly
  interpolated between the forecast steps, starting from the current metric at t = 0 (the
  forecast's own steps are 1 s apart: without interpolation the rule would be 1 s coarse);
- ``equivalent_time_s``: the stop's travel expressed in time at the current speed. Stopping
  straight (the steering centred) from speed v the vehicle still covers D = v T_eq metres, so
  its lateral travel toward the edge, D sin(he), is what the moving vehicle covers in T_eq: the
  time test is the lateral-distance test ("the stop fits in the gap to the edge") for the
  heading it has. Coast: T_eq = dead + tau (independent of v: ArduPilot's coasts are
  exponential); brake at a: T_eq = dead + v / (2a); pilot (MANUAL): reaction + recovery;
- ``latency_s``: command to autopilot (SITL: COMMAND_ACK within one 20 ms loop);
- ``period_s``: one control period: the next chance to act comes one cycle later, so acting
  then must still be soon enough;
- ``margin_s``: what the straight-stop model leaves out (the heading still turning toward the
  edge while the vehicle slows, the forecast's own error in the breach time). In ArduPilot
  SITL without it, the HOLD came 2-3 s before the breach and the rover still crossed 5 m by
  0.01-0.7 m in a third of the runs (docs/SITL.md): default 1 s.

``StopModel(kind="constant")`` is the old rule (the breach within ``within_s``, the forecast's
own 1 s steps, no interpolation): the degenerate case.

Refined online: :class:`StopWatcher` sees the action take effect on the vehicle's HEARTBEAT
(the stop mode or the disarm), integrates the fused speed until rest (or, for a pilot, the
lateral travel until it turns back) and gives :class:`Stopping` the observed equivalent time;
the model's time constant becomes the mean of the configured one (weight ``prior_stops``) and
the observed ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum

import numpy as np


class StopKind(Enum):
    COAST = "coast"  # exponential speed decay after a dead time (ArduPilot HOLD, throttle cut)
    BRAKE = "brake"  # constant deceleration after a dead time
    PILOT = "pilot"  # a pilot takes over: reaction (dead) + recovery (tau), lateral
    CONSTANT = "constant"  # the old rule: breach within ``within_s`` (forecast steps)


@dataclass(frozen=True)
class StopModel:
    """Stopping dynamics of one profile and action. Seconds, m/s^2."""

    kind: StopKind = StopKind.COAST
    dead_s: float = 0.2  # from the command's effect to the decay (coast/brake), pilot reaction
    tau_s: float = 1.9  # coast: speed time constant; pilot: recovery equivalent time
    decel_mps2: float = 0.0  # brake
    latency_s: float = 0.1  # command to autopilot
    within_s: float = 2.0  # constant kind only
    margin_s: float = 0.0  # extra time for what the model leaves out (config stopping.margin_s)

    def equivalent_time_s(self, speed_mps: float) -> float:
        """The stop's travel divided by the speed at the command (module doc)."""
        k = self.kind
        if k is StopKind.BRAKE:
            v = max(0.0, speed_mps) if math.isfinite(speed_mps) else 0.0
            return self.dead_s + v / (2.0 * self.decel_mps2)
        return self.dead_s + self.tau_s

    def needed_s(self, speed_mps: float, period_s: float) -> float:
        """How soon before the breach the action must be decided (module doc)."""
        if self.kind is StopKind.CONSTANT:
            return self.within_s
        return self.latency_s + self.equivalent_time_s(speed_mps) + period_s + self.margin_s


# Measured in ArduPilot SITL 4.8.0-dev (bench/sitl_calibrate.py, docs/SITL.md), from 3-6 m/s:
# rover HOLD T_eq 1.92-2.07 s (tau 1.90, dead 0.17-0.23), rover disarm 1.84-2.01 s (dead 0.06-
# 0.10); plane forced disarm T_eq 3.0-3.24 s (tau 2.9-3.1, dead 0.1; an unforced one, the
# companion's, is refused while moving); plane MANUAL, the pilot steering back on the truth 1 s
# after the switch from |cte| 4 m heading 3 deg toward the edge: 0.43 m further, T_eq 1.65 s.
MEASURED: dict[tuple[str, str], StopModel] = {
    ("ardupilot-rover", "hold"): StopModel(StopKind.COAST, 0.20, 1.90),
    ("ardupilot-rover", "disarm"): StopModel(StopKind.COAST, 0.08, 1.90),
    ("ardupilot-plane", "disarm"): StopModel(StopKind.COAST, 0.12, 2.95),
    ("ardupilot-plane", "manual"): StopModel(StopKind.PILOT, 1.0, 0.65),
    ("px4", "hold"): StopModel(StopKind.COAST, 0.20, 1.90),  # not measured: the rover's
    ("px4", "disarm"): StopModel(StopKind.COAST, 0.08, 1.90),
}


def measured_model(profile: str, action: str) -> StopModel | None:
    """The SITL-measured model of ``profile`` ("ardupilot-rover") after ``action`` ("hold")."""
    return MEASURED.get((profile, action))


def breach_time_s(path: np.ndarray, dt_s: float, y0: float) -> float | None:
    """When ``path`` (a quantile's y at dt, 2 dt, ..., shape (h,)) first reaches 0, linearly
    interpolated, starting from ``y0`` (the metric now) at t = 0; None if it never does."""
    hit = np.flatnonzero(path >= 0.0)
    if hit.size == 0:
        return None
    k = int(hit[0])
    prev = float(path[k - 1]) if k > 0 else float(y0)
    cur = float(path[k])
    if not math.isfinite(prev) or prev >= 0.0:
        return k * dt_s if k > 0 else 0.0
    return k * dt_s + dt_s * (-prev) / (cur - prev)


class Stopping:
    """The monitor's current stopping model: the configured one, refined by observed stops."""

    def __init__(self, model: StopModel, period_s: float, learn: bool = True, prior: float = 3.0):
        self.configured = model
        self.model = model
        self.period_s = period_s
        self.learn = learn and model.kind is not StopKind.CONSTANT
        self.prior = prior
        self.observed: list[float] = []  # equivalent times of the stops seen (s)

    def needed_s(self, speed_mps: float) -> float:
        return self.model.needed_s(speed_mps, self.period_s)

    def observe(self, equivalent_time_s: float) -> None:
        """One stop seen: its travel / speed at the command (s). Refines tau (coast, pilot) or
        the deceleration's share (brake) by a weighted mean with the configured value."""
        if not (self.learn and math.isfinite(equivalent_time_s) and equivalent_time_s > 0):
            return
        self.observed.append(equivalent_time_s)
        c = self.configured
        n, w = len(self.observed), self.prior
        if c.kind is StopKind.BRAKE:
            return  # speed-dependent: kept as configured, the observations are reported
        t_mean = (w * (c.dead_s + c.tau_s) + sum(self.observed)) / (w + n)
        self.model = replace(c, tau_s=max(0.0, t_mean - c.dead_s))


@dataclass(frozen=True)
class StopObservation:
    """One stop the monitor watched: when it began, the speed then, what it took."""

    t_ns: int
    speed_mps: float
    travel_m: float
    equivalent_time_s: float
    duration_s: float


class StopWatcher:
    """Watches the vehicle carry out the action: from the HEARTBEAT that shows it (the stop
    mode, or disarmed) to rest (< ``rest_mps``), integrating the fused speed; for a pilot
    (``lateral``) the lateral travel toward the edge until it turns back. Feed it every cycle."""

    def __init__(self, lateral: bool = False, rest_mps: float = 0.1, max_s: float = 30.0):
        self.lateral = lateral
        self.rest_mps = rest_mps
        self.max_ns = int(max_s * 1e9)
        self._t0: int | None = None
        self._last: int | None = None
        self._v0 = self._rate0 = 0.0
        self._travel = 0.0
        self._side = 0.0
        self._cte0 = 0.0

    @property
    def watching(self) -> bool:
        return self._t0 is not None

    def begin(self, t_ns: int, speed_mps: float, cte_m: float, cte_rate_mps: float) -> None:
        self._t0 = self._last = t_ns
        self._v0 = speed_mps
        self._travel = 0.0
        self._side = 1.0 if cte_m >= 0 else -1.0
        self._cte0 = cte_m
        self._rate0 = cte_rate_mps * self._side  # toward the nearer edge, > 0

    def update(
        self, t_ns: int, speed_mps: float, cte_m: float, cte_rate_mps: float
    ) -> StopObservation | None:
        """The observation when the stop is complete, else None."""
        if self._t0 is None or self._last is None or t_ns <= self._last:
            return None
        dt = (t_ns - self._last) / 1e9
        self._last = t_ns
        if not (math.isfinite(speed_mps) and math.isfinite(cte_m)):
            return None
        over = t_ns - self._t0 >= self.max_ns
        if self.lateral:
            travel = (cte_m - self._cte0) * self._side
            done = cte_rate_mps * self._side <= 0.0 or over
            base = self._rate0
        else:
            self._travel += max(0.0, speed_mps) * dt
            travel = self._travel
            done = speed_mps < self.rest_mps or over
            base = self._v0
        if not done:
            return None
        t0, self._t0 = self._t0, None
        if over or base <= 0.05:
            return None  # never came to rest, or nothing to measure against
        return StopObservation(t0, self._v0, travel, travel / base, (t_ns - t0) / 1e9)
