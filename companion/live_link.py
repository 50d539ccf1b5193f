"""The live loop's hold on its link: who the autopilot is, whether we hear it, and a link that
survives errors. Used by companion/app.py; pure where it can be (``AutopilotWatch`` takes the
driver clock in ns and returns events, it sends nothing).

``AutopilotWatch`` (faults a real link has, docs/FAULTS.md):

- identity: the autopilot is pinned (``mavlink.autopilot_sysid`` / ``--sysid``) or learnt from
  the first vehicle HEARTBEAT; that system is the only one we command. A HEARTBEAT of another
  vehicle is counted and logged once per identity, never followed, unless following is asked
  for explicitly (``mavlink.follow_new_autopilot``): then, after ``lost_ns`` without our
  autopilot's heartbeat, the next vehicle heard becomes the target, announced to the pilot
  (STATUSTEXT WARNING) and logged. A pinned system id is never left.
- peers: a GCS, another companion, a gimbal, a camera or an ADS-B receiver on the link is
  normal: logged once per identity, counted, never reported to the pilot.
- link loss: no autopilot HEARTBEAT for ``lost_ns`` -> "lost"; the next one -> "regained",
  and the streams are requested again (the autopilot may have rebooted, or a GCS reset rates).
- reboot: ``time_boot_ms`` of the autopilot's telemetry going back by more than
  ``REBOOT_BACK_MS`` -> "rebooted", streams requested again (rates reset at boot).

``ResilientLink`` wraps the transport (a ``MavlinkLink`` or ``MemoryLink``): it records what is
sent and received (tlog/MCAP) and never raises: a failing send or receive (serial adapter
unplugged, TCP peer gone) closes the link, and :meth:`ResilientLink.poll` reopens it every
``reopen_ns`` of wall clock until it works.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from mavlink_io.decode import is_vehicle_heartbeat
from mavlink_io.errors import MavlinkIOError

REBOOT_BACK_MS = 2000  # time_boot_ms this far behind the newest seen: the autopilot rebooted
BASE_STEP_MS = 10_000  # further ahead than this: not the same time base (a gap, or garbage)
REBOOT_CONFIRM = 3  # consecutive messages that must agree on a new time base
# Identities remembered (to log each once): beyond this many, new ones are counted, not kept,
# so a link full of forged identities cannot grow the monitor's memory.
MAX_IDENTITIES = 64


@dataclass(frozen=True)
class LinkEvent:
    """Something about the link worth a log line. ``pilot``: also a STATUSTEXT of that
    MAV_SEVERITY (None: the log only). ``restart_streams``: request every stream again.
    ``new_target``: the (system, component) to command from now on."""

    kind: str
    detail: str
    pilot: int | None = None
    restart_streams: bool = False
    new_target: tuple[int, int] | None = None


class AutopilotWatch:
    """Identity, loss and reboot of the autopilot (module docstring). Driver-clock ns."""

    def __init__(self, pinned_system: int | None, follow_new: bool, lost_ns: int) -> None:
        self.pinned = pinned_system
        self.follow_new = follow_new and pinned_system is None
        self.lost_ns = lost_ns
        self.target: tuple[int, int] | None = None
        self.last_heartbeat_ns: int | None = None
        self.lost = False
        self.peers: dict[tuple[int, int], int] = {}  # (system, component) -> MAV_TYPE
        self.other_vehicles: set[tuple[int, int]] = set()
        self.identities_not_kept = 0  # heartbeats of identities beyond MAX_IDENTITIES (counted)
        self.reboots = 0
        self.losses = 0
        self.retargets = 0
        self._boot_ms: int | None = None
        self._alt_ms: int | None = None  # the last message off the time base
        self._streak = 0  # consecutive messages agreeing on another time base

    def learnt(self, system: int, component: int, t_ns: int) -> list[LinkEvent]:
        """The decoder identified the autopilot (its first HEARTBEAT, or the pinned id)."""
        self.target = (system, component)
        self.last_heartbeat_ns = t_ns
        how = "pinned" if self.pinned is not None else "learnt"
        return [LinkEvent("autopilot", f"system {system} component {component} ({how})")]

    def on_heartbeat(self, pkt, t_ns: int) -> list[LinkEvent]:
        """Every HEARTBEAT received (ours, peers', other vehicles')."""
        ident = (pkt.src_system, pkt.src_component)
        if ident == self.target:
            self.last_heartbeat_ns = t_ns
            return []
        f = pkt.fields()
        mav_type, autopilot = int(f.get("type", 0)), int(f.get("autopilot", 0))
        if not is_vehicle_heartbeat(mav_type, autopilot):
            if ident in self.peers:
                return []
            if len(self.peers) >= MAX_IDENTITIES:
                self.identities_not_kept += 1
                return []
            self.peers[ident] = mav_type
            return [LinkEvent("peer", f"system {ident[0]} component {ident[1]} type {mav_type}")]
        if self.target is None:
            return []  # the decoder learns the autopilot from this one
        if self.follow_new and self._silent(t_ns):
            old = self.target
            self.target = ident
            self.last_heartbeat_ns = t_ns
            self._boot_ms, self._streak = None, 0
            self.retargets += 1
            text = f"Monitor now follows system {ident[0]} (system {old[0]} silent)"
            return [LinkEvent("autopilot", text, 4, restart_streams=True, new_target=ident)]
        if ident in self.other_vehicles:
            return []
        if len(self.other_vehicles) >= MAX_IDENTITIES:
            self.identities_not_kept += 1
            return []
        self.other_vehicles.add(ident)
        return [LinkEvent("other-vehicle", f"system {ident[0]} component {ident[1]} ignored")]

    def on_boot_ms(self, time_boot_ms: int) -> list[LinkEvent]:
        """``time_boot_ms`` of a message from the autopilot (position, attitude).

        A new time base is believed after REBOOT_CONFIRM messages agree on it (each within
        BASE_STEP_MS of the one before), never from one packet: a corrupt or forged time must
        neither fake a reboot nor move the base. Back by more than REBOOT_BACK_MS: a reboot
        (streams requested again); forward: a gap in the link, taken silently."""
        base = self._boot_ms
        if base is None or base - REBOOT_BACK_MS <= time_boot_ms <= base + BASE_STEP_MS:
            self._boot_ms = time_boot_ms if base is None else max(base, time_boot_ms)
            self._streak = 0
            return []
        alt = self._alt_ms
        if self._streak and alt is not None and abs(time_boot_ms - alt) <= BASE_STEP_MS:
            self._streak += 1
        else:
            self._streak = 1
        self._alt_ms = time_boot_ms
        if self._streak < REBOOT_CONFIRM:
            return []
        self._boot_ms, self._streak = time_boot_ms, 0
        if time_boot_ms > base:
            return []
        self.reboots += 1
        detail = f"time_boot_ms {base} -> {time_boot_ms}; requesting streams again"
        return [LinkEvent("reboot", detail, restart_streams=True)]

    def poll(self, now_ns: int) -> list[LinkEvent]:
        if self.target is None:
            return []
        silent = self._silent(now_ns)
        if silent == self.lost:
            return []
        self.lost = silent
        if silent:
            self.losses += 1
            return [LinkEvent("link", "autopilot heartbeat lost")]
        return [LinkEvent("link", "autopilot heartbeat regained", restart_streams=True)]

    def _silent(self, now_ns: int) -> bool:
        return self.last_heartbeat_ns is None or now_ns - self.last_heartbeat_ns > self.lost_ns


LinkFactory = Callable[[str, int, int], object]


def default_factory(conn: str, source_system: int, source_component: int):
    from mavlink_io.connection import MavlinkLink

    return MavlinkLink(conn, source_system, source_component)


class ResilientLink:
    """Records the traffic and survives link errors (module docstring).

    ``wall_ns``: the clock reopen attempts are paced on; ``clock_ns``: the driver clock the
    recordings are stamped with; ``on_event(kind, detail)``: one line per failure / reopen.
    The first open is not retried: a link that cannot be opened at start-up is a mistake the
    user must see (the CLI says it in one line, exit status 2)."""

    def __init__(
        self,
        conn: str,
        factory: LinkFactory,
        source: tuple[int, int],
        recorders: list,
        clock_ns: Callable[[], int],
        wall_ns: Callable[[], int],
        reopen_ns: int,
        on_event: Callable[[str, str], None],
    ) -> None:
        self.conn = conn
        self._factory = factory
        self._source = list(source)
        self._recorders = recorders
        self._clock_ns = clock_ns
        self._wall_ns = wall_ns
        self._reopen_ns = reopen_ns
        self._on_event = on_event
        self._signing_key: bytes | None = None
        self.failures = 0
        self.reopens = 0
        self.packets_received = 0
        self._next_try: int | None = None
        self._last_error = ""
        self._link = factory(conn, *source)

    @property
    def up(self) -> bool:
        return self._link is not None

    def set_source_system(self, system_id: int) -> None:
        self._source[0] = system_id
        if self._link is not None:
            self._link.set_source_system(system_id)

    def setup_signing(self, key: bytes) -> None:
        self._signing_key = key
        if self._link is not None:
            self._link.setup_signing(key)

    def send(self, msg) -> bytes | None:
        """Send a typed message; None when the link is down (the message is dropped)."""
        if self._link is None:
            return None
        try:
            raw = self._link.send(msg)
        except MavlinkIOError as exc:
            self._fail(exc)
            return None
        if self._recorders:
            t = self._clock_ns()
            for r in self._recorders:
                r.write(raw, t)
        return raw

    def recv(self, timeout_s: float) -> list:
        if self._link is None:
            return []
        try:
            pkts = self._link.recv(timeout_s=timeout_s)
        except MavlinkIOError as exc:
            self._fail(exc)
            return []
        self.packets_received += len(pkts)
        return pkts

    def record_received(self, pkts, t_ns: int) -> None:
        for r in self._recorders:
            for pkt in pkts:
                if not pkt.bad:
                    r.write(pkt.raw, t_ns)

    def poll(self) -> bool:
        """Try to reopen a failed link when due; True when it was reopened just now."""
        if self._link is not None or self._wall_ns() < self._next_try:
            return False
        try:
            link = self._factory(self.conn, *self._source)
            if self._signing_key is not None:
                link.setup_signing(self._signing_key)
        except MavlinkIOError as exc:
            self._next_try = self._wall_ns() + self._reopen_ns
            if str(exc) != self._last_error:  # one line per kind of failure, not per attempt
                self._last_error = str(exc)
                self._on_event("link-error", f"reopen failed: {exc}; still trying")
            return False
        self._link = link
        self.reopens += 1
        self._last_error = ""
        self._on_event("link-error", f"{self.conn} reopened")
        return True

    def _fail(self, exc: Exception) -> None:
        self.failures += 1
        self.close()
        self._next_try = self._wall_ns() + self._reopen_ns
        s = self._reopen_ns / 1e9
        self._on_event("link-error", f"{exc}; reopening every {s:g} s")

    def close(self) -> None:
        link, self._link = self._link, None
        if link is not None:
            link.close()
