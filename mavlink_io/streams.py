"""Ask the autopilot for the telemetry the monitor needs, and ask again when it goes quiet.

First choice: MAV_CMD_SET_MESSAGE_INTERVAL (511) per message. If no ACK arrives within
``ack_timeout_ns`` or the autopilot answers UNSUPPORTED/DENIED/FAILED, fall back to
REQUEST_DATA_STREAM (66), the legacy per-group request old firmware understands. A stream
that stays silent for ``quiet_periods`` of its period (at least ``min_quiet_ns``) is requested
again (a GCS may have reset the rates). Pure: ``poll(now_ns)`` returns what to send.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum

from mavlink_io.commands import MavCmd, MavResult, set_message_interval_command
from mavlink_io.messages import CommandAck, CommandLong, RequestDataStream

MSG_SYSTEM_TIME = 2
MSG_GPS_RAW_INT = 24
MSG_ATTITUDE = 30
MSG_GLOBAL_POSITION_INT = 33
MSG_VFR_HUD = 74
MSG_EKF_STATUS_REPORT = 193

# Rates (Hz) the monitor asks for by default.
DEFAULT_RATES_HZ: Mapping[int, float] = {
    MSG_GLOBAL_POSITION_INT: 10.0,
    MSG_ATTITUDE: 10.0,
    MSG_VFR_HUD: 4.0,
    MSG_GPS_RAW_INT: 4.0,
    MSG_SYSTEM_TIME: 1.0,
    MSG_EKF_STATUS_REPORT: 2.0,
}

# MAV_DATA_STREAM groups as ArduPilot assigns these messages to them.
STREAM_OF_MESSAGE: Mapping[int, int] = {
    MSG_GLOBAL_POSITION_INT: 6,  # POSITION
    MSG_ATTITUDE: 10,  # EXTRA1
    MSG_VFR_HUD: 11,  # EXTRA2
    MSG_GPS_RAW_INT: 2,  # EXTENDED_STATUS
    MSG_SYSTEM_TIME: 12,  # EXTRA3
    MSG_EKF_STATUS_REPORT: 12,  # EXTRA3
}


class StreamMethod(Enum):
    MESSAGE_INTERVAL = "set_message_interval"
    DATA_STREAM = "request_data_stream"


@dataclass(frozen=True)
class StreamStats:
    requests_sent: int
    rerequests: int
    method: StreamMethod
    fell_back: bool


class StreamRequester:
    """Keeps the autopilot streaming ``rates_hz`` {message id: Hz} to us."""

    def __init__(
        self,
        target_system: int,
        target_component: int,
        rates_hz: Mapping[int, float] = DEFAULT_RATES_HZ,
        ack_timeout_ns: int = 1_500_000_000,
        quiet_periods: float = 5.0,
        min_quiet_ns: int = 2_000_000_000,
    ) -> None:
        self.target = (target_system, target_component)
        self.rates_hz = dict(rates_hz)
        self.ack_timeout_ns = ack_timeout_ns
        self.method = StreamMethod.MESSAGE_INTERVAL
        self._quiet_ns = {
            mid: max(int(quiet_periods * 1e9 / hz), min_quiet_ns) for mid, hz in rates_hz.items()
        }
        self._last_seen: dict[int, int] = {}
        self._last_request: dict[int, int] = {}
        self._awaiting_ack_since: int | None = None
        self._acked = False
        self._fell_back = False
        self._requests = 0
        self._rerequests = 0

    @property
    def stats(self) -> StreamStats:
        return StreamStats(self._requests, self._rerequests, self.method, self._fell_back)

    def restart(self) -> None:
        """Request every stream again, negotiating the method anew: the autopilot rebooted
        (its rates reset at boot, and new firmware may answer SET_MESSAGE_INTERVAL otherwise)
        or it is back after a link loss. Counters are kept."""
        self.method = StreamMethod.MESSAGE_INTERVAL
        self._acked = False
        self._awaiting_ack_since = None
        self._last_request.clear()
        self._last_seen.clear()

    def on_message(self, msg_id: int, now_ns: int) -> None:
        """Note that a message arrived from the autopilot."""
        if msg_id in self.rates_hz:
            self._last_seen[msg_id] = now_ns

    def on_ack(self, ack: CommandAck, now_ns: int) -> None:
        if (
            ack.command != MavCmd.SET_MESSAGE_INTERVAL
            or self.method is not StreamMethod.MESSAGE_INTERVAL
        ):
            return
        if ack.result == MavResult.ACCEPTED:
            self._acked = True
            self._awaiting_ack_since = None
        elif ack.result in (MavResult.UNSUPPORTED, MavResult.DENIED, MavResult.FAILED):
            self._fall_back()

    def _fall_back(self) -> None:
        self.method = StreamMethod.DATA_STREAM
        self._fell_back = True
        self._awaiting_ack_since = None
        self._last_request.clear()  # request everything again, the new way

    def _request(self, mids: list[int], now_ns: int) -> list[CommandLong | RequestDataStream]:
        out: list[CommandLong | RequestDataStream] = []
        if self.method is StreamMethod.MESSAGE_INTERVAL:
            for mid in mids:
                interval_us = int(1e6 / self.rates_hz[mid])
                out.append(set_message_interval_command(*self.target, mid, interval_us))
            if not self._acked and self._awaiting_ack_since is None:
                self._awaiting_ack_since = now_ns
        else:
            streams: dict[int, float] = {}
            for mid in mids:
                sid = STREAM_OF_MESSAGE.get(mid)
                if sid is not None:
                    streams[sid] = max(streams.get(sid, 0.0), self.rates_hz[mid])
            for sid, hz in sorted(streams.items()):
                out.append(RequestDataStream(*self.target, sid, max(1, round(hz)), 1))
        for mid in mids:
            self._last_request[mid] = now_ns
        self._requests += len(out)
        return out

    def poll(self, now_ns: int) -> tuple[CommandLong | RequestDataStream, ...]:
        if (
            self._awaiting_ack_since is not None
            and now_ns - self._awaiting_ack_since >= self.ack_timeout_ns
        ):
            self._fall_back()
        due: list[int] = []
        for mid, quiet_ns in self._quiet_ns.items():
            asked = self._last_request.get(mid)
            if asked is None:
                due.append(mid)
                continue
            seen = self._last_seen.get(mid, asked)
            if now_ns - max(seen, asked) >= quiet_ns:
                due.append(mid)
                self._rerequests += 1
        return tuple(self._request(due, now_ns)) if due else ()
