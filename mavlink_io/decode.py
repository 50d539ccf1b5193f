"""MAVLink messages (or raw bytes) -> the typed samples of mavlink_io/samples.py.

The only module that reads pymavlink message fields for telemetry. ``Decoder`` is pure: it
takes a message and the driver's time ``t_ns`` (int ns: monotonic live, log time in replay) and
returns a tuple of samples; it never reads a clock and never raises on bad input, it counts.

Wire conventions (MAVLINK.md): GLOBAL_POSITION_INT lat/lon degE7, alt mm, vx/vy cm/s, hdg cdeg
with 65535 = unknown; lat = lon = 0 means "no fix" on ArduPilot and is ignored. The learned
component's outputs arrive as two NAMED_VALUE_FLOAT (default ``ACT_CTE`` in metres, ``ACT_HE``
in DEGREES, the unit TinyTaxiNet and our datasets use) sharing one ``time_boot_ms``, or as one
DEBUG_VECT with x = cte, y = he. ``EstimatorMapping`` says which; ``he_unit`` says the unit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from mavlink_io._mav import BAD_DATA_ID, UNKNOWN_ID, mavlink, new_codec
from mavlink_io.samples import (
    Attitude,
    EkfStatus,
    EstimatorOutput,
    GpsStatus,
    HudSample,
    PositionFix,
    Sample,
    SystemTime,
    VehicleState,
)
from mavlink_io.wire import Packet

NAMED_VALUE_NAME_MAX = 10  # bytes, NAMED_VALUE_FLOAT.name is char[10]

_HDG_UNKNOWN = 65535
_U16_UNKNOWN = 65535
_SATS_UNKNOWN = 255
_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
# HEARTBEAT senders that are never the autopilot we monitor.
_NOT_AUTOPILOT_TYPES = frozenset(
    {
        mavlink.MAV_TYPE_GCS,
        mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
        mavlink.MAV_TYPE_GIMBAL,
        mavlink.MAV_TYPE_ADSB,
        mavlink.MAV_TYPE_CAMERA,
    }
)


class EstimatorTransport(Enum):
    """How the learned component's outputs travel."""

    NAMED_VALUE_FLOAT = "named_value_float"
    DEBUG_VECT = "debug_vect"


class AngleUnit(Enum):
    """Unit of the heading error on the wire."""

    DEG = "deg"
    RAD = "rad"


@dataclass(frozen=True)
class EstimatorMapping:
    """Where the estimator's cte (metres, > 0 left) and he (> 0 nose left) are on the wire.

    ``transport`` NAMED_VALUE_FLOAT: ``cte_name`` and ``he_name`` are two NAMED_VALUE_FLOAT
    names (at most 10 bytes) paired by equal ``time_boot_ms``. DEBUG_VECT: the message named
    ``debug_vect_name`` carries x = cte, y = he. ``he_unit``: unit of he on the wire (default
    degrees). ``source_system``: accept estimator outputs only from this system id (None: any).
    """

    transport: EstimatorTransport = EstimatorTransport.NAMED_VALUE_FLOAT
    cte_name: str = "ACT_CTE"
    he_name: str = "ACT_HE"
    debug_vect_name: str = "ACT"
    he_unit: AngleUnit = AngleUnit.DEG
    source_system: int | None = None

    def __post_init__(self) -> None:
        from mavlink_io.errors import MavlinkIOError

        for key in ("cte_name", "he_name", "debug_vect_name"):
            value = getattr(self, key)
            if not value or len(value.encode()) > NAMED_VALUE_NAME_MAX:
                raise MavlinkIOError(
                    f"estimator mapping {key}={value!r}: expected 1 to "
                    f"{NAMED_VALUE_NAME_MAX} bytes (MAVLink name field)"
                )
        if self.cte_name == self.he_name:
            raise MavlinkIOError(
                f"estimator mapping cte_name = he_name = {self.cte_name!r}: expected two names"
            )

    def he_to_rad(self, value: float) -> float:
        """Wire heading error -> radians (NaN stays NaN)."""
        return math.radians(value) if self.he_unit is AngleUnit.DEG else float(value)

    def he_to_wire(self, he_rad: float) -> float:
        """Radians -> the wire unit (used by the emulator, so both ends share one rule)."""
        return math.degrees(he_rad) if self.he_unit is AngleUnit.DEG else float(he_rad)


@dataclass(frozen=True)
class DecoderStats:
    """Counters of a Decoder (a snapshot; all counts since construction)."""

    messages: int = 0  # messages given to decode(), BAD_DATA included
    samples: int = 0  # typed samples produced
    bad_data: int = 0  # BAD_DATA from the byte parser (bad prefix, bad CRC, bad length...)
    crc_errors: int = 0  # the subset of bad_data whose reason is a CRC mismatch
    bad_signatures: int = 0  # the subset refused for its signature (signing key? replay?)
    unknown_messages: int = 0  # ids the dialect does not know
    no_fix_positions: int = 0  # GLOBAL_POSITION_INT with lat = lon = 0
    # HEARTBEAT of a GCS, companion, gimbal, camera or ADS-B receiver: normal on a link
    peer_heartbeats: int = 0
    foreign_heartbeats: int = 0  # HEARTBEAT of another vehicle (not the autopilot we monitor)
    foreign_messages: int = 0  # telemetry from another system than the autopilot, dropped
    estimator_nan: int = 0  # estimator outputs with a NaN value (still passed on)
    estimator_unpaired: int = 0  # a cte or he whose partner never arrived at that time_boot_ms
    estimator_duplicates: int = 0  # an output repeated (same stamp, same values), dropped
    estimator_out_of_order: int = 0  # an output stamped before the last one, dropped
    estimator_restarts: int = 0  # the estimator's stamps went back by more than a restart gap
    ignored: int = 0  # well-formed messages the decoder has no use for


_STAT_NAMES = tuple(DecoderStats.__dataclass_fields__)

# Learning the autopilot: a vehicle identity must send this many heartbeats within the window
# first (a real autopilot sends one a second). One heartbeat of a made-up identity (line
# noise that happens to pass the CRC, a forger, a fuzzer) must not become the target.
CONFIRM_HEARTBEATS = 2
CONFIRM_WINDOW_NS = 5_000_000_000
_MAX_CANDIDATES = 16

# An estimator output stamped this much (ms) before the previous one is a restart of the
# estimator's (or the autopilot's) clock, not a late packet: it starts a new time base.
ESTIMATOR_RESTART_MS = 3000


def is_vehicle_heartbeat(mav_type: int, autopilot: int) -> bool:
    """True for a HEARTBEAT that can be a vehicle's autopilot (not a GCS, companion, gimbal,
    camera or ADS-B receiver, and not MAV_AUTOPILOT_INVALID)."""
    return mav_type not in _NOT_AUTOPILOT_TYPES and autopilot != mavlink.MAV_AUTOPILOT_INVALID


class Decoder:
    """Turns pymavlink messages + t_ns into typed samples. Pure: no clock, no I/O, no raising.

    The autopilot is identified by ``autopilot_system``/``autopilot_component`` when given;
    with only ``autopilot_system``, its component comes from that system's first vehicle
    HEARTBEAT; with neither, it is the first vehicle identity (not a GCS, companion, gimbal,
    camera or ADS-B; system 1-254) to send CONFIRM_HEARTBEATS heartbeats within
    CONFIRM_WINDOW_NS. Until it is known, telemetry from any system is accepted.
    """

    def __init__(
        self,
        mapping: EstimatorMapping | None = None,
        autopilot_system: int | None = None,
        autopilot_component: int | None = None,
    ) -> None:
        self.mapping = mapping or EstimatorMapping()
        self.autopilot_system = autopilot_system
        self.autopilot_component = autopilot_component
        self._c = dict.fromkeys(_STAT_NAMES, 0)
        self._parser = new_codec(0, 0)
        # (time_boot_ms, cte or None, he or None) waiting for its partner
        self._pending: tuple[int, float | None, float | None] | None = None
        self._last_est: tuple[int, float, float] | None = None  # (stamp ms, cte, he wire)
        # vehicle identities heard before the autopilot is known: (system, comp) -> (n, first t)
        self._candidates: dict[tuple[int, int], tuple[int, int]] = {}
        m = self.mapping
        self._cte_key = m.cte_name
        self._he_key = m.he_name

    # -- public -----------------------------------------------------------------------------
    @property
    def stats(self) -> DecoderStats:
        return DecoderStats(**self._c)

    def decode(self, msg: Packet, t_ns: int) -> tuple[Sample, ...]:
        """One received Packet (or the pymavlink message inside one) -> samples at ``t_ns``."""
        if isinstance(msg, Packet):
            msg = msg._py
        c = self._c
        c["messages"] += 1
        mid = msg.get_msgId()
        if mid == BAD_DATA_ID:
            c["bad_data"] += 1
            reason = str(getattr(msg, "reason", ""))
            if "CRC" in reason:
                c["crc_errors"] += 1
            elif "signature" in reason.lower():  # pymavlink: "Invalid signature"
                c["bad_signatures"] += 1
            return ()
        if mid == UNKNOWN_ID:
            c["unknown_messages"] += 1
            return ()
        handler = _HANDLERS.get(mid)
        if handler is None:
            c["ignored"] += 1
            return ()
        out = handler(self, msg, t_ns)
        c["samples"] += len(out)
        return out

    def decode_bytes(self, data: bytes, t_ns: int) -> tuple[Sample, ...]:
        """Raw MAVLink bytes (any split, garbage allowed) -> samples; partial packets are kept
        for the next call. Corrupt input is counted in ``stats.bad_data``, never raised."""
        msgs = self._parser.parse_buffer(data) or ()
        out: list[Sample] = []
        for msg in msgs:
            out.extend(self.decode(msg, t_ns))
        return tuple(out)

    def learn_autopilot(self, system_id: int, component_id: int) -> None:
        """Fix the autopilot identity (e.g. from configuration)."""
        self.autopilot_system = system_id
        self.autopilot_component = component_id

    # -- helpers ----------------------------------------------------------------------------
    def _from_autopilot_system(self, msg) -> bool:
        if self.autopilot_system is None or msg.get_srcSystem() == self.autopilot_system:
            return True
        self._c["foreign_messages"] += 1
        return False

    def _heartbeat(self, msg, t_ns: int) -> tuple[Sample, ...]:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if not is_vehicle_heartbeat(msg.type, msg.autopilot):
            self._c["peer_heartbeats"] += 1
            return ()
        if self.autopilot_system is None or self.autopilot_component is None:
            if self.autopilot_system not in (None, sysid) or not 1 <= sysid <= 254:
                self._c["foreign_heartbeats"] += 1
                return ()
            if self.autopilot_system is None and not self._confirmed(sysid, compid, t_ns):
                return ()
            self.learn_autopilot(sysid, compid)
        if sysid != self.autopilot_system or (
            self.autopilot_component is not None and compid != self.autopilot_component
        ):
            self._c["foreign_heartbeats"] += 1
            return ()
        return (
            VehicleState(
                t_ns=t_ns,
                system_id=sysid,
                component_id=compid,
                vehicle_type=int(msg.type),
                autopilot=int(msg.autopilot),
                custom_mode=int(msg.custom_mode),
                armed=bool(msg.base_mode & _ARMED),
            ),
        )

    def _confirmed(self, sysid: int, compid: int, t_ns: int) -> bool:
        """Count a heartbeat of a would-be autopilot; True when it has sent enough."""
        cands = self._candidates
        n, first = cands.get((sysid, compid), (0, t_ns))
        if t_ns - first > CONFIRM_WINDOW_NS:
            n, first = 0, t_ns
        n += 1
        if n >= CONFIRM_HEARTBEATS:
            cands.clear()
            return True
        cands.pop((sysid, compid), None)
        cands[(sysid, compid)] = (n, first)
        if len(cands) > _MAX_CANDIDATES:  # the oldest made-up identity goes
            del cands[next(iter(cands))]
        return False

    def _position(self, msg, t_ns: int) -> tuple[Sample, ...]:
        if not self._from_autopilot_system(msg):
            return ()
        if msg.lat == 0 and msg.lon == 0:
            self._c["no_fix_positions"] += 1
            return ()
        hdg = None if msg.hdg == _HDG_UNKNOWN else math.radians(msg.hdg / 100.0)
        return (
            PositionFix(
                t_ns=t_ns,
                lat_deg=msg.lat * 1e-7,
                lon_deg=msg.lon * 1e-7,
                alt_m=msg.alt * 1e-3,
                vn_mps=msg.vx * 0.01,
                ve_mps=msg.vy * 0.01,
                heading_rad=hdg,
                time_boot_ms=int(msg.time_boot_ms),
            ),
        )

    def _attitude(self, msg, t_ns: int) -> tuple[Sample, ...]:
        if not self._from_autopilot_system(msg):
            return ()
        return (
            Attitude(
                t_ns=t_ns,
                roll_rad=float(msg.roll),
                pitch_rad=float(msg.pitch),
                yaw_rad=float(msg.yaw),
                yawspeed_radps=float(msg.yawspeed),
                time_boot_ms=int(msg.time_boot_ms),
            ),
        )

    def _hud(self, msg, t_ns: int) -> tuple[Sample, ...]:
        if not self._from_autopilot_system(msg):
            return ()
        return (
            HudSample(
                t_ns=t_ns,
                heading_rad=math.radians(msg.heading),
                groundspeed_mps=float(msg.groundspeed),
            ),
        )

    def _gps(self, msg, t_ns: int) -> tuple[Sample, ...]:
        if not self._from_autopilot_system(msg):
            return ()
        # eph is HDOP x 100 (dimensionless, 65535 unknown); GpsStatus.eph_m carries HDOP.
        eph = None if msg.eph == _U16_UNKNOWN else msg.eph / 100.0
        h_acc = getattr(msg, "h_acc", 0)  # extension field: 0 when the sender leaves it out
        sats = int(msg.satellites_visible)
        return (
            GpsStatus(
                t_ns=t_ns,
                fix_type=int(msg.fix_type),
                satellites=-1 if sats == _SATS_UNKNOWN else sats,
                eph_m=eph,
                h_acc_m=h_acc * 1e-3 if h_acc else None,
            ),
        )

    def _system_time(self, msg, t_ns: int) -> tuple[Sample, ...]:
        if not self._from_autopilot_system(msg):
            return ()
        if msg.time_unix_usec == 0:  # autopilot has no UTC yet
            self._c["ignored"] += 1
            return ()
        return (SystemTime(t_ns=t_ns, time_unix_usec=int(msg.time_unix_usec)),)

    def _ekf(self, msg, t_ns: int) -> tuple[Sample, ...]:
        if not self._from_autopilot_system(msg):
            return ()
        return (
            EkfStatus(
                t_ns=t_ns, flags=int(msg.flags), pos_horiz_variance=float(msg.pos_horiz_variance)
            ),
        )

    def _estimator_source_ok(self, msg) -> bool:
        want = self.mapping.source_system
        if want is None or msg.get_srcSystem() == want:
            return True
        self._c["foreign_messages"] += 1
        return False

    def _in_order(self, stamp_ms: int, cte: float, he_wire: float) -> bool:
        """Duplicates (same stamp and values: a packet routed twice) and outputs stamped
        before the last one (reordered) are dropped and counted: each output is one control
        cycle, and a repeat would count twice in the policy's debounce. A stamp more than
        ESTIMATOR_RESTART_MS back is a restarted clock and accepted. Stamp 0 = unstamped."""
        last = self._last_est
        c = self._c
        if last is not None and stamp_ms != 0 and last[0] != 0:
            if stamp_ms == last[0] and _same(cte, last[1]) and _same(he_wire, last[2]):
                c["estimator_duplicates"] += 1
                return False
            if last[0] - ESTIMATOR_RESTART_MS < stamp_ms < last[0]:
                c["estimator_out_of_order"] += 1
                return False
            if stamp_ms <= last[0] - ESTIMATOR_RESTART_MS:
                c["estimator_restarts"] += 1
        self._last_est = (stamp_ms, cte, he_wire)
        return True

    def _emit_estimator(
        self, t_ns: int, cte: float, he_wire: float, stamp_ms: int
    ) -> tuple[Sample, ...]:
        if not self._in_order(stamp_ms, float(cte), float(he_wire)):
            return ()
        out = EstimatorOutput(t_ns=t_ns, cte_m=float(cte), he_rad=self.mapping.he_to_rad(he_wire))
        if math.isnan(out.cte_m) or math.isnan(out.he_rad):
            self._c["estimator_nan"] += 1
        return (out,)

    def _named_value(self, msg, t_ns: int) -> tuple[Sample, ...]:
        if self.mapping.transport is not EstimatorTransport.NAMED_VALUE_FLOAT:
            self._c["ignored"] += 1
            return ()
        name = _name(msg.name)
        if name not in (self._cte_key, self._he_key):
            self._c["ignored"] += 1
            return ()
        if not self._estimator_source_ok(msg):
            return ()
        tb = int(msg.time_boot_ms)
        value = float(msg.value)
        pend = self._pending
        if pend is not None and pend[0] != tb:
            self._c["estimator_unpaired"] += 1
            pend = None
        cte, he = (None, None) if pend is None else (pend[1], pend[2])
        if name == self._cte_key:
            if cte is not None:  # the same name twice at one time: keep the newest
                self._c["estimator_unpaired"] += 1
            cte = value
        else:
            if he is not None:
                self._c["estimator_unpaired"] += 1
            he = value
        if cte is not None and he is not None:
            self._pending = None
            return self._emit_estimator(t_ns, cte, he, tb)
        self._pending = (tb, cte, he)
        return ()

    def _debug_vect(self, msg, t_ns: int) -> tuple[Sample, ...]:
        m = self.mapping
        if m.transport is not EstimatorTransport.DEBUG_VECT or _name(msg.name) != m.debug_vect_name:
            self._c["ignored"] += 1
            return ()
        if not self._estimator_source_ok(msg):
            return ()
        return self._emit_estimator(t_ns, msg.x, msg.y, int(msg.time_usec) // 1000)


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def _name(raw) -> str:
    if isinstance(raw, bytes | bytearray):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


_HANDLERS = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: Decoder._heartbeat,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: Decoder._position,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: Decoder._attitude,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: Decoder._hud,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: Decoder._gps,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: Decoder._system_time,
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: Decoder._ekf,
    mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: Decoder._named_value,
    mavlink.MAVLINK_MSG_ID_DEBUG_VECT: Decoder._debug_vect,
}
