"""Autopilot profiles: vehicle identity and custom-mode numbers, and the stop action per profile.

Mode numbers (MAVLINK.md): ArduPilot Rover MANUAL 0, HOLD 4, AUTO 10, GUIDED 15; ArduPilot
Plane MANUAL 0, AUTO 10, RTL 11, LOITER 12, GUIDED 15 (no HOLD: on the ground the options are
MANUAL or a disarm); PX4 custom_mode = main << 16 | sub << 24, Hold = AUTO (4) / LOITER (3).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from mavlink_io.commands import arm_disarm_command, set_mode_command
from mavlink_io.errors import MavlinkIOError
from mavlink_io.messages import CommandLong


class AutopilotProfile(Enum):
    ARDUPILOT_ROVER = "ardupilot-rover"
    ARDUPILOT_PLANE = "ardupilot-plane"
    PX4 = "px4"


class StopAction(Enum):
    """What the companion asks the autopilot to do when a violation is predicted."""

    HOLD = "hold"
    MANUAL = "manual"
    DISARM = "disarm"
    WARN_ONLY = "warn"


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode: main mode in byte 2, sub mode in byte 3."""
    return (main << 16) | (sub << 24)


@dataclass(frozen=True)
class ProfileInfo:
    profile: AutopilotProfile
    mav_type: int  # HEARTBEAT.type the autopilot sends
    autopilot: int  # HEARTBEAT.autopilot
    modes: tuple[tuple[str, int], ...]  # (name, custom_mode)
    actions: tuple[StopAction, ...]  # the stop actions this autopilot supports

    def mode(self, name: str) -> int:
        for n, v in self.modes:
            if n == name.upper():
                return v
        raise MavlinkIOError(
            f"mode {name!r} unknown for {self.profile.value}; expected one of "
            + ", ".join(n for n, _ in self.modes)
        )

    def mode_name(self, custom_mode: int) -> str:
        for n, v in self.modes:
            if v == custom_mode:
                return n
        return f"MODE({custom_mode})"


MAV_TYPE_FIXED_WING = 1
MAV_TYPE_GROUND_ROVER = 10
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12

PROFILES: dict[AutopilotProfile, ProfileInfo] = {
    AutopilotProfile.ARDUPILOT_ROVER: ProfileInfo(
        AutopilotProfile.ARDUPILOT_ROVER,
        MAV_TYPE_GROUND_ROVER,
        MAV_AUTOPILOT_ARDUPILOTMEGA,
        (("MANUAL", 0), ("HOLD", 4), ("AUTO", 10), ("GUIDED", 15)),
        (StopAction.HOLD, StopAction.DISARM, StopAction.WARN_ONLY),
    ),
    AutopilotProfile.ARDUPILOT_PLANE: ProfileInfo(
        AutopilotProfile.ARDUPILOT_PLANE,
        MAV_TYPE_FIXED_WING,
        MAV_AUTOPILOT_ARDUPILOTMEGA,
        (("MANUAL", 0), ("AUTO", 10), ("RTL", 11), ("LOITER", 12), ("GUIDED", 15)),
        (StopAction.MANUAL, StopAction.DISARM, StopAction.WARN_ONLY),
    ),
    AutopilotProfile.PX4: ProfileInfo(
        AutopilotProfile.PX4,
        MAV_TYPE_FIXED_WING,
        MAV_AUTOPILOT_PX4,
        (
            ("MANUAL", px4_custom_mode(1)),
            ("HOLD", px4_custom_mode(4, 3)),
            ("MISSION", px4_custom_mode(4, 4)),
        ),
        (StopAction.HOLD, StopAction.DISARM, StopAction.WARN_ONLY),
    ),
}


def profile_info(profile: AutopilotProfile | str) -> ProfileInfo:
    """Registry lookup; accepts the Enum or its string value ("ardupilot-rover")."""
    try:
        key = profile if isinstance(profile, AutopilotProfile) else AutopilotProfile(profile)
    except ValueError:
        raise MavlinkIOError(
            f"autopilot profile {profile!r}: expected one of "
            + ", ".join(p.value for p in AutopilotProfile)
        ) from None
    return PROFILES[key]


def action_command(
    profile: AutopilotProfile | str,
    action: StopAction,
    target_system: int,
    target_component: int,
) -> CommandLong | None:
    """The COMMAND_LONG that performs ``action`` on this autopilot; None for WARN_ONLY."""
    info = profile_info(profile)
    if action not in info.actions:
        raise MavlinkIOError(
            f"action {action.value!r} is not available on {info.profile.value}; expected one of "
            + ", ".join(a.value for a in info.actions)
        )
    if action is StopAction.WARN_ONLY:
        return None
    if action is StopAction.DISARM:
        return arm_disarm_command(target_system, target_component, arm=False)
    name = "HOLD" if action is StopAction.HOLD else "MANUAL"
    return set_mode_command(target_system, target_component, info.mode(name))
