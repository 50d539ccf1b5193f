"""Bytes <-> typed messages: the encoder, the packet parser and ``Packet``.

``Packet`` is what leaves this room from a link or a byte stream: the raw bytes (for tlog and
MCAP recording, lossless), the header fields, and ``message()`` giving the typed dataclass of
mavlink_io/messages.py where one exists. The pymavlink object rides along privately so the
Decoder need not parse twice; other rooms should not touch it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from mavlink_io import messages as m
from mavlink_io._mav import BAD_DATA_ID, UNKNOWN_ID, mavlink, new_codec
from mavlink_io._mav import encode as _encode

# typed message class -> (pymavlink class, MAVLink message name)
_TO_WIRE: dict[type, Any] = {
    m.Heartbeat: mavlink.MAVLink_heartbeat_message,
    m.StatusText: mavlink.MAVLink_statustext_message,
    m.CommandLong: mavlink.MAVLink_command_long_message,
    m.CommandAck: mavlink.MAVLink_command_ack_message,
    m.RequestDataStream: mavlink.MAVLink_request_data_stream_message,
    m.NamedValueFloat: mavlink.MAVLink_named_value_float_message,
    m.DebugVect: mavlink.MAVLink_debug_vect_message,
    m.GlobalPositionInt: mavlink.MAVLink_global_position_int_message,
    m.AttitudeMsg: mavlink.MAVLink_attitude_message,
    m.VfrHud: mavlink.MAVLink_vfr_hud_message,
    m.GpsRawInt: mavlink.MAVLink_gps_raw_int_message,
    m.SystemTimeMsg: mavlink.MAVLink_system_time_message,
    m.EkfStatusReport: mavlink.MAVLink_ekf_status_report_message,
    m.RcChannelsOverride: mavlink.MAVLink_rc_channels_override_message,
    m.ParamSet: mavlink.MAVLink_param_set_message,
}
_FROM_WIRE: dict[int, type] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: m.Heartbeat,
    mavlink.MAVLINK_MSG_ID_STATUSTEXT: m.StatusText,
    mavlink.MAVLINK_MSG_ID_COMMAND_LONG: m.CommandLong,
    mavlink.MAVLINK_MSG_ID_COMMAND_ACK: m.CommandAck,
    mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: m.RequestDataStream,
    mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: m.NamedValueFloat,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: m.GlobalPositionInt,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: m.AttitudeMsg,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: m.VfrHud,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: m.SystemTimeMsg,
    mavlink.MAVLINK_MSG_ID_PARAM_VALUE: m.ParamValue,
    mavlink.MAVLINK_MSG_ID_SIMSTATE: m.SimState,
}
_RENAMED = {"mav_type": "type", "rate_hz": "req_message_rate", "stream_id": "req_stream_id"}
_RENAMED.update({"start": "start_stop"})


def _bytes_name(s: str) -> bytes:
    return s.encode("ascii")


def to_pymavlink(msg: m.OutMessage):
    """Typed message -> pymavlink message object (private to mavlink_io)."""
    cls = _TO_WIRE[type(msg)]
    if isinstance(msg, m.CommandLong):
        return cls(
            msg.target_system, msg.target_component, msg.command, msg.confirmation, *msg.params
        )
    if isinstance(msg, m.StatusText):
        return cls(msg.severity, msg.text, msg.id, msg.chunk_seq)
    if isinstance(msg, m.NamedValueFloat):
        return cls(msg.time_boot_ms, _bytes_name(msg.name), msg.value)
    if isinstance(msg, m.DebugVect):
        return cls(_bytes_name(msg.name), msg.time_usec, msg.x, msg.y, msg.z)
    if isinstance(msg, m.Heartbeat):
        return cls(
            msg.mav_type, msg.autopilot, msg.base_mode, msg.custom_mode, msg.system_status, 3
        )
    if isinstance(msg, m.RequestDataStream):
        return cls(msg.target_system, msg.target_component, msg.stream_id, msg.rate_hz, msg.start)
    if isinstance(msg, m.CommandAck):
        return cls(
            msg.command, msg.result, msg.progress, 0, msg.target_system, msg.target_component
        )
    if isinstance(msg, m.RcChannelsOverride):
        return cls(msg.target_system, msg.target_component, *msg.channels)
    if isinstance(msg, m.ParamSet):
        name = _bytes_name(msg.name)
        return cls(msg.target_system, msg.target_component, name, msg.value, msg.param_type)
    # Shallow (asdict deep-copies): every field is a plain number; this runs per packet sent.
    return cls(**{f.name: getattr(msg, f.name) for f in dataclasses.fields(msg)})


def _from_pymavlink(py) -> m.OutMessage | None:
    cls = _FROM_WIRE.get(py.get_msgId())
    if cls is None:
        return None
    if cls is m.CommandLong:
        p = (py.param1, py.param2, py.param3, py.param4, py.param5, py.param6, py.param7)
        return m.CommandLong(py.target_system, py.target_component, py.command, py.confirmation, p)
    if cls is m.StatusText:
        text = py.text.encode("latin-1") if isinstance(py.text, str) else bytes(py.text)
        return m.StatusText(py.severity, text, py.id, py.chunk_seq)
    if cls is m.NamedValueFloat:
        name = py.name.decode() if isinstance(py.name, bytes) else py.name
        return m.NamedValueFloat(py.time_boot_ms, name.split("\x00", 1)[0], py.value)
    if cls is m.ParamValue:
        name = py.param_id.decode() if isinstance(py.param_id, bytes) else py.param_id
        return m.ParamValue(
            name.split("\x00", 1)[0],
            float(py.param_value),
            py.param_type,
            py.param_count,
            py.param_index,
        )
    kwargs = {f.name: getattr(py, _RENAMED.get(f.name, f.name)) for f in dataclasses.fields(cls)}
    return cls(**kwargs)


@dataclass(frozen=True)
class Packet:
    """One received MAVLink packet, or one BAD_DATA run when ``bad`` is set.

    ``raw``: the packet's bytes as on the wire (signature included). ``msg_id`` is -1 and
    ``name`` 'BAD_DATA' for corrupt input, ``reason`` says why (e.g. a CRC mismatch).
    """

    raw: bytes
    msg_id: int
    name: str
    src_system: int
    src_component: int
    bad: bool = False
    reason: str = ""
    _py: Any = field(default=None, repr=False, compare=False)

    def message(self) -> m.OutMessage | None:
        """The typed message of messages.py, or None for types this room does not model."""
        return None if self.bad or self._py is None else _from_pymavlink(self._py)

    def fields(self) -> dict[str, Any]:
        """Every field as plain Python values (for JSON logs and MCAP), bytes as text."""
        if self._py is None:
            return {"reason": self.reason}
        d = self._py.to_dict()
        d.pop("mavpackettype", None)
        return d


def packet_from_pymavlink(py) -> Packet:
    """Wrap a pymavlink message (from a link or parser) into a Packet."""
    mid = py.get_msgId()
    if mid == BAD_DATA_ID:
        return Packet(bytes(py.data), -1, "BAD_DATA", 0, 0, True, str(py.reason), py)
    name = py.get_type()
    if mid == UNKNOWN_ID:
        mid = -2
    return Packet(
        bytes(py.get_msgbuf()), mid, name, py.get_srcSystem(), py.get_srcComponent(), False, "", py
    )


class PacketParser:
    """Incremental byte-stream parser: feed any chunks, get Packets; never raises on garbage."""

    def __init__(self) -> None:
        self._codec = new_codec(0, 0)

    def feed(self, data: bytes) -> list[Packet]:
        return [packet_from_pymavlink(p) for p in (self._codec.parse_buffer(data) or ())]


class Encoder:
    """Typed messages -> bytes with one identity (system, component) and sequence counter."""

    def __init__(self, source_system: int, source_component: int) -> None:
        self._codec = new_codec(source_system, source_component)

    @property
    def source_system(self) -> int:
        return self._codec.srcSystem

    @source_system.setter
    def source_system(self, value: int) -> None:
        self._codec.srcSystem = value

    def encode(self, msg: m.OutMessage) -> bytes:
        return _encode(self._codec, to_pymavlink(msg))
