"""Who the companion is on the link, and who the autopilot is.

The companion announces itself with a HEARTBEAT at 1 Hz as MAV_TYPE_ONBOARD_CONTROLLER (18),
MAV_AUTOPILOT_INVALID (8): never MAV_TYPE_GCS, which would defeat the autopilot's GCS
failsafe. It uses the autopilot's system id (learnt from the autopilot's first HEARTBEAT) and a
component id in 191..194 (MAV_COMP_ID_ONBOARD_COMPUTER..4). Pure objects: ``poll(now_ns)``
returns what to send, so tests drive time by hand.
"""

from __future__ import annotations

from dataclasses import dataclass

from mavlink_io.errors import MavlinkIOError
from mavlink_io.messages import Heartbeat
from mavlink_io.samples import VehicleState

MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAV_COMP_ID_ONBOARD_COMPUTER = 191
COMPANION_COMPONENTS = range(191, 195)
HEARTBEAT_PERIOD_NS = 1_000_000_000


def check_component_id(component_id: int) -> int:
    """Validate a companion component id (191..194); returns it."""
    if component_id not in COMPANION_COMPONENTS:
        raise MavlinkIOError(
            f"component_id={component_id}: expected 191..194 (MAV_COMP_ID_ONBOARD_COMPUTER1-4)"
        )
    return component_id


def companion_heartbeat(system_status: int = MAV_STATE_ACTIVE) -> Heartbeat:
    """The companion's HEARTBEAT content (never a GCS heartbeat)."""
    return Heartbeat(
        mav_type=MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot=MAV_AUTOPILOT_INVALID,
        base_mode=0,
        custom_mode=0,
        system_status=system_status,
    )


class HeartbeatSchedule:
    """Emits one companion HEARTBEAT per ``period_ns``; the first poll emits immediately.

    If a poll comes late (a stalled loop), one heartbeat is sent, not a burst to catch up.
    """

    def __init__(self, period_ns: int = HEARTBEAT_PERIOD_NS, system_status: int = MAV_STATE_ACTIVE):
        self.period_ns = period_ns
        self.system_status = system_status
        self._next_ns: int | None = None

    def poll(self, now_ns: int) -> tuple[Heartbeat, ...]:
        if self._next_ns is not None and now_ns < self._next_ns:
            return ()
        self._next_ns = (
            now_ns + self.period_ns
            if self._next_ns is None or now_ns - self._next_ns >= self.period_ns
            else self._next_ns + self.period_ns
        )
        return (companion_heartbeat(self.system_status),)


@dataclass(frozen=True)
class AutopilotId:
    system_id: int
    component_id: int


class AutopilotTracker:
    """Learns the autopilot's (system, component) from its first VehicleState and remembers
    when it was last heard (for a stale-link health check)."""

    def __init__(self, fixed: AutopilotId | None = None) -> None:
        self.autopilot: AutopilotId | None = fixed
        self.last_heartbeat_ns: int | None = None

    def observe(self, state: VehicleState) -> bool:
        """Feed a decoded autopilot HEARTBEAT; True when it taught us the identity just now."""
        learnt = False
        if self.autopilot is None:
            self.autopilot = AutopilotId(state.system_id, state.component_id)
            learnt = True
        if (state.system_id, state.component_id) == (
            self.autopilot.system_id,
            self.autopilot.component_id,
        ):
            self.last_heartbeat_ns = state.t_ns
        return learnt

    def silent_for_ns(self, now_ns: int) -> int | None:
        """ns since the last autopilot heartbeat, None before the first."""
        return None if self.last_heartbeat_ns is None else now_ns - self.last_heartbeat_ns
