"""The companion's end of a live link, assembled: identity, stream requests, decoding.

``MavlinkSession`` owns a MavlinkLink and the pure pieces of this room and runs them on an
injected clock: the 1 Hz companion HEARTBEAT, learning the autopilot from its first
HEARTBEAT (then adopting its system id on the link), SET_MESSAGE_INTERVAL with its fallback
and re-requests, and the Decoder. ``poll()`` returns the typed samples and COMMAND_ACKs that
arrived; the caller (the live app) feeds samples to the core and ACKs to its command
transactions. Nothing here blocks longer than ``poll``'s ``timeout_s``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from mavlink_io.connection import MavlinkLink
from mavlink_io.decode import Decoder, DecoderStats, EstimatorMapping
from mavlink_io.identity import (
    AutopilotId,
    AutopilotTracker,
    HeartbeatSchedule,
    check_component_id,
)
from mavlink_io.messages import CommandAck, OutMessage, StatusText
from mavlink_io.samples import Sample, VehicleState
from mavlink_io.statustext import Severity, StatusTextSender
from mavlink_io.streams import DEFAULT_RATES_HZ, StreamRequester, StreamStats


@dataclass(frozen=True)
class SessionConfig:
    """``conn``: connection string; ``component_id`` 191..194; ``system_id``: None = learn
    it from the autopilot (heartbeats go out as ``initial_system_id`` until then);
    ``rates_hz``: {message id: Hz} to request (empty: request nothing); ``signing_key``:
    32 bytes or None."""

    conn: str
    component_id: int = 191
    system_id: int | None = None
    initial_system_id: int = 1
    mapping: EstimatorMapping = field(default_factory=EstimatorMapping)
    rates_hz: Mapping[int, float] = field(default_factory=lambda: dict(DEFAULT_RATES_HZ))
    signing_key: bytes | None = None


@dataclass(frozen=True)
class PollResult:
    samples: tuple[Sample, ...]
    acks: tuple[CommandAck, ...]
    texts: tuple[tuple[int, int, StatusText], ...]  # (src system, src component, packet)


@dataclass(frozen=True)
class SessionStats:
    decoder: DecoderStats
    streams: StreamStats | None
    autopilot: AutopilotId | None
    packets_sent: int
    packets_received: int
    last_autopilot_heartbeat_ns: int | None


class MavlinkSession:
    """A live companion link. ``recorder(raw)`` sees every packet sent and received."""

    def __init__(
        self,
        config: SessionConfig,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        recorder: Callable[[bytes], None] | None = None,
    ) -> None:
        self.config = config
        self.clock_ns = clock_ns
        comp = check_component_id(config.component_id)
        sysid = config.system_id or config.initial_system_id
        self.link = MavlinkLink(config.conn, sysid, comp, recorder=recorder)
        if config.signing_key is not None:
            self.link.setup_signing(config.signing_key)
        self.tracker = AutopilotTracker()
        # A configured system id restricts which autopilot is learnt; its component is learnt.
        self.decoder = Decoder(config.mapping, autopilot_system=config.system_id)
        self.heartbeat = HeartbeatSchedule()
        self.streams: StreamRequester | None = None
        self._texts = StatusTextSender()

    @property
    def autopilot(self) -> AutopilotId | None:
        """The autopilot's (system, component) once heard; None before."""
        return self.tracker.autopilot

    def _learnt(self, state: VehicleState) -> None:
        self.link.set_source_system(state.system_id)
        if self.config.rates_hz:
            self.streams = StreamRequester(
                state.system_id, state.component_id, self.config.rates_hz
            )

    def poll(self, timeout_s: float = 0.0) -> PollResult:
        """Send what is due, receive what arrived (waiting up to ``timeout_s``), decode it."""
        now = self.clock_ns()
        for hb in self.heartbeat.poll(now):
            self.link.send(hb)
        samples: list[Sample] = []
        acks: list[CommandAck] = []
        texts: list[tuple[int, int, StatusText]] = []
        for pkt in self.link.recv(timeout_s):
            t = self.clock_ns()
            for s in self.decoder.decode(pkt, t):
                samples.append(s)
                if isinstance(s, VehicleState) and self.tracker.observe(s):
                    self._learnt(s)
            ap = self.tracker.autopilot
            if pkt.bad or ap is None or pkt.src_system != ap.system_id:
                continue
            if self.streams is not None:
                self.streams.on_message(pkt.msg_id, t)
            msg = pkt.message()
            if isinstance(msg, CommandAck):
                acks.append(msg)
                if self.streams is not None:
                    self.streams.on_ack(msg, t)
            elif isinstance(msg, StatusText):
                texts.append((pkt.src_system, pkt.src_component, msg))
        if self.streams is not None:
            for out in self.streams.poll(self.clock_ns()):
                self.link.send(out)
        return PollResult(tuple(samples), tuple(acks), tuple(texts))

    def send(self, msg: OutMessage) -> None:
        self.link.send(msg)

    def send_statustext(self, text: str, severity: Severity) -> int:
        """Send ``text`` (chunked beyond 50 bytes); returns the number of packets."""
        packets = self._texts.packets(text, severity)
        for p in packets:
            self.link.send(p)
        return len(packets)

    @property
    def stats(self) -> SessionStats:
        return SessionStats(
            decoder=self.decoder.stats,
            streams=None if self.streams is None else self.streams.stats,
            autopilot=self.tracker.autopilot,
            packets_sent=self.link.packets_sent,
            packets_received=self.link.packets_received,
            last_autopilot_heartbeat_ns=self.tracker.last_heartbeat_ns,
        )

    def close(self) -> None:
        self.link.close()

    def __enter__(self) -> MavlinkSession:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
