"""How the SITL driver moves the sticks: a steering angle and a target speed -> RC PWM.

The learned controller (sim/controller.py) outputs the study's steering angle ``steer`` (rad,
> 0 left) for a 5 m wheelbase. The real vehicles are not that vehicle (ArduRover's ``rover`` is
an RC car with a ~0.5 m effective wheelbase; ``plane-steering`` turns its nose wheel), so the
driver does not pass the angle through: it asks the autopilot for the TURN RATE the study's
bicycle would have, ``r = v tan(steer) / L`` (rad/s, v the ground speed), in a mode where the
steering stick is a turn-rate demand and ArduPilot's own steering controller makes the vehicle
follow it:

- rover: ACRO (steering stick = turn rate, full stick ``ACRO_TURN_RATE`` deg/s; throttle stick
  = desired speed, full stick ``CRUISE_SPEED * 100 / CRUISE_THROTTLE`` m/s);
- plane: FBWA on the ground (rudder = turn rate through the ground steering controller, full
  rudder ``GROUND_STEER_DPS`` deg/s; throttle direct, so the driver closes a speed loop).

Why turn rate (ACRO / FBWA), not MANUAL steering or GUIDED targets (measured, docs/SITL.md):
MANUAL maps the stick to the steering servo; on the rover one microsecond of stick is ~0.7 deg
of the study's steering and the default 30 us dead zone swallows everything below ~20 deg.
GUIDED is not a taxi mode on Plane. Turn-rate modes keep the study's kinematics (he' = v/L
tan(steer)) and leave the lag of a real steering controller in the loop; RC override (obeyed
from system 255 only) is the one interface both vehicles share.

A pilot who has taken over in Plane MANUAL steers the nose wheel directly: ``manual_gain``
(rad/s of yaw per unit rudder per m/s, measured) turns the same turn-rate demand into a
deflection. PWM: 1000..2000 us, 1500 centre; stick > 0 (PWM > 1500) turns right (clockwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

PWM_MID, PWM_HALF = 1500, 500


def _pwm(x: float) -> int:
    """Stick deflection in [-1, 1] -> PWM us."""
    return int(round(PWM_MID + PWM_HALF * max(-1.0, min(1.0, x))))


@dataclass(frozen=True)
class SticksSpec:
    """One vehicle's driving interface (module doc). Modes are ArduPilot custom modes."""

    vehicle: str
    drive_mode: int  # the mode the learned controller drives in (rover ACRO 1, plane FBWA 5)
    hold_mode: int | None  # the vehicle's stop mode (rover HOLD 4), None: none
    manual_mode: int  # MANUAL (0 on both)
    steer_channel: int  # 1-based: rover 1 (steering), plane 4 (rudder)
    throttle_channel: int
    full_turn_rate_dps: float  # turn rate at full stick in drive_mode
    speed_stick: bool  # True: throttle stick = desired speed (rover); False: direct throttle
    full_speed_mps: float = 0.0  # speed at full throttle stick (speed_stick)
    throttle_ff_per_mps: float = 0.027  # direct throttle: feed-forward per m/s of target speed
    throttle_kp: float = 0.08  # per m/s of speed error
    throttle_ki: float = 0.04  # per m/s s
    manual_gain: float = 0.0  # MANUAL: yaw rad/s per unit rudder per m/s (plane)

    def channels(self, steer_stick: float, throttle: float) -> tuple[int, ...]:
        """RC override channels 1..max: the two sticks, every other channel left alone."""
        n = max(self.steer_channel, self.throttle_channel)
        ch = [65535] * n
        ch[self.steer_channel - 1] = _pwm(steer_stick)
        ch[self.throttle_channel - 1] = _pwm(throttle) if self.speed_stick else _thr(throttle)
        return tuple(ch)

    def turn_stick(self, turn_rate_ccw_radps: float) -> float:
        """Stick for a turn-rate demand (rad/s, > 0 counter-clockwise = left) in drive_mode."""
        return -math.degrees(turn_rate_ccw_radps) / self.full_turn_rate_dps

    def manual_stick(self, turn_rate_ccw_radps: float, speed_mps: float) -> float:
        """Rudder deflection giving that turn rate in MANUAL at ``speed_mps``."""
        if self.manual_gain <= 0 or speed_mps < 0.5:
            return 0.0
        return -turn_rate_ccw_radps / (self.manual_gain * speed_mps)

    def speed_stick_for(self, speed_mps: float) -> float:
        return speed_mps / self.full_speed_mps


def _thr(x: float) -> int:
    """Direct throttle in [0, 1] -> PWM (1000 = idle)."""
    return int(round(1000 + 1000 * max(0.0, min(1.0, x))))


ROVER = SticksSpec(
    "rover",
    drive_mode=1,  # ACRO
    hold_mode=4,  # HOLD
    manual_mode=0,
    steer_channel=1,
    throttle_channel=3,
    # ACRO_TURN_RATE 45 (sim/sitl.py) x 0.948: ArduRover reaches 0.948 of a turn-rate demand
    # (bench.sitl_calibrate steering, at 5 and 10 deg/s), so the bicycle's rate is what it gets
    full_turn_rate_dps=42.7,
    speed_stick=True,
    full_speed_mps=5.0 * 100 / 30,  # rover.parm: CRUISE_SPEED 5, CRUISE_THROTTLE 30
)
PLANE = SticksSpec(
    "plane",
    drive_mode=5,  # FBWA
    hold_mode=None,
    manual_mode=0,
    steer_channel=4,
    throttle_channel=3,
    full_turn_rate_dps=46.2,  # GROUND_STEER_DPS 45 x 1.027, measured as the rover's
    speed_stick=False,
    manual_gain=math.radians(4.02),  # measured: 1.0 deg/s at rudder 0.05 and 5 m/s, in MANUAL
)
STICKS = {"rover": ROVER, "plane": PLANE}


class SpeedLoop:
    """PI speed control on a direct throttle (plane); the rover's ACRO has its own."""

    def __init__(self, spec: SticksSpec) -> None:
        self.spec = spec
        self.integral = 0.0

    def throttle(self, target_mps: float, speed_mps: float, dt_s: float) -> float:
        s = self.spec
        if s.speed_stick:
            return s.speed_stick_for(target_mps)
        err = target_mps - speed_mps
        self.integral = max(-5.0, min(5.0, self.integral + err * dt_s))
        ff = s.throttle_ff_per_mps * target_mps
        return ff + s.throttle_kp * err + s.throttle_ki * self.integral
