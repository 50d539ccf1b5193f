"""A ground station on SITL's serial0: what it hears, and the few things it sends.

``GroundStation(conn)`` connects as system 255 (ArduPilot's ``SYSID_MYGCS``: the only sender
whose RC_CHANNELS_OVERRIDE it obeys), component 190, and keeps, from every packet it receives:

- ``sim_s``: simulated time (s) from the autopilot's ``time_boot_ms``, kept increasing across
  an autopilot reboot (``reboots`` counts them: time_boot_ms jumping back; ``boot_sim_s``: the
  sim_s at which the current boot was seen, and ``pose`` is forgotten then);
- the vehicle's HEARTBEAT (``mode``, ``armed``) and its ``mode_log`` [(sim_s, custom_mode)];
- ``texts``: every STATUSTEXT [(sim_s, severity, text, src_system, src_component)];
- ``heartbeats``: {(system, component): (type, autopilot)} of everything that beat, e.g. the
  companion (type 18, autopilot 8, component 191) routed here by ArduPilot;
- ``pose``: the TRUE simulated position and yaw (SITL's SIMSTATE, not the EKF) with its time;
  ``velocity_ne``: the EKF's ground velocity (GLOBAL_POSITION_INT); ``ekf_yaw_rad`` (ATTITUDE);
- ``acks``: COMMAND_ACKs [(sim_s, command, result)]; ``params``: PARAM_VALUEs by name.

Everything synchronises on MAVLink traffic: :meth:`wait_until` pumps packets until a predicate
holds, bounded by simulated seconds and by a wall-clock guard (a hung SITL fails, never hangs).
It sends a GCS HEARTBEAT every simulated second (ArduPilot sends STATUSTEXT only to links that
have spoken). Pure bookkeeping, no threads; one loop owns it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from mavlink_io import messages as m
from mavlink_io.commands import MavCmd, MavResult
from mavlink_io.connection import MavlinkLink
from mavlink_io.errors import MavlinkIOError
from sim.errors import SimError

GCS_SYSTEM, GCS_COMPONENT = 255, 190
MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID = 6, 8
MSG_SIMSTATE = 164
_ARMED = 128
_TIMED = frozenset({"ATTITUDE", "GLOBAL_POSITION_INT", "SYSTEM_TIME", "SCALED_IMU2"})


class SitlTimeout(SimError):
    """A wait on SITL ran out of simulated or wall-clock time."""


@dataclass(frozen=True)
class Pose:
    """SITL's true state at simulated time ``t_s``: WGS84 position, yaw rad clockwise from
    north; ``speed_mps`` and ``course_rad`` from the last GLOBAL_POSITION_INT velocity."""

    t_s: float
    lat_deg: float
    lon_deg: float
    yaw_rad: float
    speed_mps: float
    course_rad: float


@dataclass(frozen=True)
class Text:
    t_s: float
    severity: int
    text: str
    src_system: int
    src_component: int


class GroundStation:
    """See the module docstring. ``on_pose(pose)`` is called for each new true pose."""

    def __init__(
        self,
        conn: str,
        connect_timeout_s: float = 30.0,
        component: int = GCS_COMPONENT,
        on_pose: Callable[[Pose], None] | None = None,
    ) -> None:
        self.conn = conn
        self.component = component
        self.link = _connect(conn, component, connect_timeout_s)
        self.on_pose = on_pose
        self.vehicle_system: int | None = None
        self.sim_s = 0.0
        self.reboots = 0
        self._boot_ms: int | None = None
        self.boot_sim_s = 0.0  # sim_s at which this boot was seen: its time_boot_ms offset
        self.mode: int | None = None
        self.armed: bool | None = None
        self.mode_log: list[tuple[float, int]] = []
        self.texts: list[Text] = []
        self.heartbeats: dict[tuple[int, int], tuple[int, int]] = {}
        # (sim_s, system, component, type, autopilot) of every HEARTBEAT heard
        self.heartbeat_log: list[tuple[float, int, int, int, int]] = []
        self.acks: list[tuple[float, int, int]] = []
        self.missed_acks = 0  # commands whose effect was seen without their COMMAND_ACK
        self.params: dict[str, float] = {}
        self.pose: Pose | None = None
        self.velocity_ne: tuple[float, float] = (0.0, 0.0)
        self.ekf_yaw_rad: float | None = None
        self.gpi_hdg_rad: float | None = None
        self.counts: dict[str, int] = {}
        self.arrivals: dict[str, list[float]] = {}  # message name -> sim_s of each (if tracked)
        self.track: set[str] = set()
        self.packets = 0
        self._next_hb_sim = 0.0
        self._next_hb_wall = 0.0

    # -- receiving ------------------------------------------------------------------------------
    def pump(self, timeout_s: float = 0.01) -> int:
        """Receive what is there (waiting up to ``timeout_s`` wall s for the first packet),
        update the state, send the heartbeat when due. Returns the packets handled."""
        try:
            pkts = self.link.recv(timeout_s=timeout_s)
        except MavlinkIOError as exc:
            raise SimError(f"ground station link lost: {exc}") from exc
        for p in pkts:
            self._handle(p)
        self.packets += len(pkts)
        self._heartbeat()
        return len(pkts)

    def drain(self, max_packets: int = 100_000) -> int:
        """Read everything already waiting (a backlog left while nobody pumped): ArduPilot
        drops a COMMAND_ACK that does not fit its transmit buffer, so a command must not
        be sent into a full one."""
        n = 0
        while n < max_packets:
            k = self.pump(0.0)
            if k == 0:
                return n
            n += k
        return n

    def _clock(self, boot_ms: int) -> None:
        if self._boot_ms is not None and boot_ms + 1000 < self._boot_ms:
            self.reboots += 1  # time_boot_ms went back: the autopilot restarted
            self.boot_sim_s = self.sim_s
            self.pose = None  # the previous boot's; this boot's comes with its SIMSTATE
        self._boot_ms = boot_ms
        self.sim_s = max(self.sim_s, self.boot_sim_s + boot_ms / 1000.0)

    def _handle(self, p) -> None:
        if p.bad:
            return
        name = p.name
        py = p._py
        self.counts[name] = self.counts.get(name, 0) + 1
        vehicle = p.src_component == 1 and p.src_system != GCS_SYSTEM
        if vehicle and name in _TIMED:
            self._clock(int(py.time_boot_ms))
        if name in self.track:
            self.arrivals.setdefault(name, []).append(self.sim_s)
        if name == "HEARTBEAT":
            key = (p.src_system, p.src_component)
            self.heartbeats[key] = (int(py.type), int(py.autopilot))
            self.heartbeat_log.append((self.sim_s, *key, int(py.type), int(py.autopilot)))
            if vehicle and int(py.type) not in (MAV_TYPE_GCS, 18):
                self.vehicle_system = p.src_system
                mode = int(py.custom_mode)
                if mode != self.mode:
                    self.mode_log.append((self.sim_s, mode))
                self.mode = mode
                self.armed = bool(py.base_mode & _ARMED)
        elif name == "STATUSTEXT":
            text = py.text if isinstance(py.text, str) else py.text.decode("latin-1")
            self.texts.append(
                Text(
                    self.sim_s, int(py.severity), text.rstrip("\x00"), p.src_system, p.src_component
                )
            )
        elif name == "COMMAND_ACK" and vehicle:
            self.acks.append((self.sim_s, int(py.command), int(py.result)))
        elif name == "PARAM_VALUE":
            msg = p.message()
            self.params[msg.name] = msg.value
        elif name == "GLOBAL_POSITION_INT" and vehicle:
            self.velocity_ne = (py.vx * 0.01, py.vy * 0.01)
            if py.hdg != 65535:
                self.gpi_hdg_rad = math.radians(py.hdg / 100.0)
        elif name == "ATTITUDE" and vehicle:
            self.ekf_yaw_rad = float(py.yaw)
        elif name == "SIMSTATE" and vehicle:
            vn, ve = self.velocity_ne
            self.pose = Pose(
                self.sim_s,
                py.lat * 1e-7,
                py.lng * 1e-7,
                float(py.yaw) % (2 * math.pi),
                math.hypot(vn, ve),
                math.atan2(ve, vn) % (2 * math.pi),
            )
            if self.on_pose is not None:
                self.on_pose(self.pose)

    # -- sending --------------------------------------------------------------------------------
    @property
    def target(self) -> tuple[int, int]:
        return (self.vehicle_system or 1, 1)

    def send(self, msg) -> None:
        self.link.send(msg)

    def _heartbeat(self) -> None:
        now = time.monotonic()
        if self.sim_s >= self._next_hb_sim or now >= self._next_hb_wall:
            self._next_hb_sim = self.sim_s + 1.0
            self._next_hb_wall = now + 1.0
            self.link.send(m.Heartbeat(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 4))

    def wait_until(
        self, pred: Callable[[], bool], sim_s: float | None = None, wall_s: float = 120.0, what=""
    ) -> None:
        """Pump until ``pred()``; SitlTimeout after ``sim_s`` simulated or ``wall_s`` wall s."""
        t_end = None if sim_s is None else self.sim_s + sim_s
        wall_end = time.monotonic() + wall_s
        while not pred():
            if t_end is not None and self.sim_s >= t_end:
                raise SitlTimeout(f"{what or 'condition'}: not within {sim_s:g} simulated s")
            if time.monotonic() >= wall_end:
                raise SitlTimeout(
                    f"{what or 'condition'}: not within {wall_s:g} wall s "
                    f"(simulated time {self.sim_s:.1f} s)"
                )
            self.pump(0.02)

    def run_for(self, sim_s: float, wall_s: float = 120.0) -> None:
        """Pump for ``sim_s`` simulated seconds."""
        end = self.sim_s + sim_s
        self.wait_until(lambda: self.sim_s >= end, wall_s=wall_s, what=f"{sim_s:g} simulated s")

    def wait_text(
        self, fragment: str, sim_s: float = 120.0, wall_s: float = 120.0, after_s: float = -1.0
    ) -> Text:
        """The first STATUSTEXT containing ``fragment`` heard at sim_s > ``after_s`` (so far or
        later; ``after_s=gcs.boot_sim_s``: in this boot, not the one before a reboot, whose
        texts were all heard at or before it)."""
        found: list[Text] = []

        def seen() -> bool:
            found[:] = [t for t in self.texts if fragment in t.text and t.t_s > after_s][:1]
            return bool(found)

        try:
            self.wait_until(seen, sim_s, wall_s, f"STATUSTEXT {fragment!r}")
        except SitlTimeout as exc:  # say what was heard: an earlier boot's text, or nothing
            heard = [round(t.t_s, 3) for t in self.texts if fragment in t.text]
            raise SitlTimeout(
                f"{exc} (after sim {after_s:g} s; heard at sim s {heard or 'never'}; "
                f"reboots {self.reboots}, this boot seen at sim {self.boot_sim_s:g} s)"
            ) from None
        return found[0]

    def command(
        self,
        command: int,
        params: tuple[float, ...] = (),
        sim_s: float = 5.0,
        wall_s: float = 30.0,
        attempts: int = 3,
    ) -> MavResult:
        """COMMAND_LONG to the vehicle; the result of its COMMAND_ACK (TIMEOUT after
        ``attempts`` sends of ``sim_s`` simulated s each)."""
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        self.drain()
        for attempt in range(attempts):
            n = len(self.acks)
            self.send(m.CommandLong(*self.target, int(command), attempt, p))
            try:
                self.wait_until(
                    lambda n=n: any(a[1] == int(command) for a in self.acks[n:]),
                    sim_s,
                    wall_s,
                    f"COMMAND_ACK {int(command)}",
                )
            except SitlTimeout:
                continue
            return MavResult(next(a[2] for a in self.acks[n:] if a[1] == int(command)))
        return MavResult.TIMEOUT

    def set_mode(self, custom_mode: int, **kw) -> MavResult:
        return self.command(MavCmd.DO_SET_MODE, (1.0, float(custom_mode)), **kw)

    def arm(self, arm: bool = True, force: bool = True, **kw) -> MavResult:
        from mavlink_io.commands import ARM_FORCE_MAGIC

        return self.command(
            MavCmd.COMPONENT_ARM_DISARM,
            (1.0 if arm else 0.0, ARM_FORCE_MAGIC if force else 0.0),
            **kw,
        )

    def set_rates(self, rates_hz: Mapping[int, float]) -> None:
        """SET_MESSAGE_INTERVAL for each {message id: Hz} (0: off), each acknowledged."""
        for mid, hz in rates_hz.items():
            interval = -1.0 if hz <= 0 else 1e6 / hz
            result = self.command(MavCmd.SET_MESSAGE_INTERVAL, (float(mid), interval))
            if result is not MavResult.ACCEPTED:
                raise SimError(f"SET_MESSAGE_INTERVAL {mid} at {hz} Hz: {result.name}")

    def set_param(self, name: str, value: float, sim_s: float = 5.0) -> None:
        """PARAM_SET, confirmed by the PARAM_VALUE echo."""
        self.params.pop(name, None)
        self.send(m.ParamSet(*self.target, name, float(value)))
        self.wait_until(lambda: name in self.params, sim_s, what=f"PARAM_VALUE {name}")
        if not math.isclose(self.params[name], value, rel_tol=1e-6, abs_tol=1e-6):
            raise SimError(f"parameter {name}: set {value}, autopilot has {self.params[name]}")

    def rc_override(self, channels: tuple[int, ...]) -> None:
        """RC_CHANNELS_OVERRIDE of channels 1..len (65535: leave that channel alone)."""
        ch = tuple(int(c) for c in channels) + (65535,) * (8 - len(channels))
        self.send(m.RcChannelsOverride(*self.target, ch))

    def reconnect(self, timeout_s: float = 60.0) -> None:
        """A new TCP connection to the same serial0 (after an autopilot reboot, which closes
        it); everything heard so far is kept."""
        self.link.close()
        self.link = _connect(self.conn, self.component, timeout_s)
        self._next_hb_sim = self._next_hb_wall = 0.0

    def wait_reboot(
        self, before: int, rates_hz: Mapping[int, float] | None = None, wall_s: float = 90.0
    ) -> None:
        """After a reboot command: read until the old connection goes quiet (the rebooting
        SITL closes serial0), connect again, ask again for ``rates_hz`` (a reboot forgets
        SET_MESSAGE_INTERVAL, and a timed message is what shows the new clock), and read until
        time_boot_ms has gone back (``reboots`` > ``before``); a silent connection is retried."""
        end = time.monotonic() + wall_s
        quiet_since = time.monotonic()
        while time.monotonic() - quiet_since < 0.5 and time.monotonic() < end:
            try:
                if self.pump(0.05):
                    quiet_since = time.monotonic()
            except SimError:
                break  # closed: gone already
        while self.reboots <= before:
            if time.monotonic() >= end:
                raise SitlTimeout(f"autopilot reboot not seen within {wall_s:g} wall s")
            self.reconnect(timeout_s=max(1.0, end - time.monotonic()))
            for mid, hz in (rates_hz or {30: 10.0}).items():  # unacknowledged: no clock yet
                interval = -1.0 if hz <= 0 else 1e6 / hz
                p = (float(mid), interval, 0.0, 0.0, 0.0, 0.0, 0.0)
                self.send(m.CommandLong(*self.target, MavCmd.SET_MESSAGE_INTERVAL, 0, p))
            heard = time.monotonic() + 10.0
            while self.reboots <= before and time.monotonic() < min(heard, end):
                try:
                    self.pump(0.05)
                except SimError:
                    break

    def texts_from(self, component: int) -> list[Text]:
        return [t for t in self.texts if t.src_component == component]

    def close(self) -> None:
        self.link.close()

    def __enter__(self) -> GroundStation:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _connect(conn: str, component: int, timeout_s: float) -> MavlinkLink:
    """SITL opens serial0 a moment after it starts: retry until it accepts."""
    end = time.monotonic() + timeout_s
    while True:
        try:
            return MavlinkLink(conn, GCS_SYSTEM, component)
        except MavlinkIOError as exc:
            if time.monotonic() >= end:
                raise SimError(
                    f"cannot reach SITL at {conn} within {timeout_s:g} s: {exc}"
                ) from exc
            time.sleep(0.1)
