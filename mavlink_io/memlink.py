"""An in-process MAVLink link: two ends with :class:`MavlinkLink`'s interface over byte queues.

What one end sends the other receives, as bytes through the same pymavlink parser a socket's
bytes go through (signing, CRC, BAD_DATA for garbage). It lets the live monitor and the
emulator run in one process on an injected clock (tests of link faults, ``bench.soak``),
hours of simulated time in minutes, with the live code path unchanged.

Faults at the wire: ``down = True`` on either end drops everything sent either way (a cable
pulled, a radio out of range); ``fail_with(text)`` makes the next ``recv`` or ``send`` raise
:class:`MavlinkIOError` (a serial adapter unplugged) and the end stays broken until a new pair
is made, as a closed file descriptor does.

    a, b = memory_pair("mem:autopilot", "mem:companion", (1, 1), (1, 191))
    a.send(Heartbeat(...)); b.recv()  # -> [Packet(HEARTBEAT)]
"""

from __future__ import annotations

from collections import deque

from mavlink_io._mav import encode, new_codec
from mavlink_io.errors import MavlinkIOError
from mavlink_io.wire import Packet, packet_from_pymavlink, to_pymavlink


class _Conn:
    """What callers may reach through ``link._conn`` on a MavlinkLink: the codec and no fd."""

    def __init__(self, codec) -> None:
        self.mav = codec
        self.fd = None


class MemoryLink:
    """One end of an in-process link (module docstring). Not thread-safe: one loop owns it."""

    def __init__(self, name: str, source_system: int, source_component: int) -> None:
        self.spec = name
        self._codec = new_codec(source_system, source_component)
        self._conn = _Conn(self._codec)
        self._inbox: deque[bytes] = deque()
        self._parsed: deque[Packet] = deque()
        self.peer: MemoryLink | None = None
        self.recorder = None
        self.packets_sent = 0
        self.packets_received = 0
        self.down = False
        self._error: str | None = None
        self.closed = False

    # -- identity (as MavlinkLink) --------------------------------------------------------------
    @property
    def source_system(self) -> int:
        return self._codec.srcSystem

    def set_source_system(self, system_id: int) -> None:
        self._codec.srcSystem = system_id

    def setup_signing(self, key: bytes, sign_outgoing: bool = True, allow_unsigned: bool = False):
        from mavlink_io.signing import apply_signing

        apply_signing(self._codec, key, sign_outgoing, allow_unsigned)

    # -- faults ---------------------------------------------------------------------------------
    def fail_with(self, text: str) -> None:
        """From now on ``recv`` and ``send`` raise MavlinkIOError(text) (a dead device)."""
        self._error = text

    def _check(self) -> None:
        if self._error is not None:
            raise MavlinkIOError(f"MAVLink link {self.spec} failed: {self._error}")
        if self.closed:
            raise MavlinkIOError(f"MAVLink link {self.spec} is closed")

    # -- I/O ------------------------------------------------------------------------------------
    def send(self, msg) -> bytes:
        buf = encode(self._codec, to_pymavlink(msg))
        self.send_raw(buf)
        return buf

    def send_raw(self, data: bytes, record: bool = True) -> None:
        self._check()
        self.packets_sent += 1
        peer = self.peer
        if peer is not None and not (self.down or peer.down or peer.closed):
            peer._inbox.append(bytes(data))
        if record and self.recorder is not None:
            self.recorder(data)

    def recv(self, timeout_s: float = 0.0, max_packets: int = 256) -> list[Packet]:
        """Packets that have arrived (never waits: the caller's clock is simulated)."""
        self._check()
        while self._inbox and len(self._parsed) < max_packets:
            for py in self._codec.parse_buffer(self._inbox.popleft()) or ():
                self._parsed.append(packet_from_pymavlink(py))
        out = []
        while self._parsed and len(out) < max_packets:
            pkt = self._parsed.popleft()
            out.append(pkt)
            self.packets_received += 1
            if self.recorder is not None and not pkt.bad:
                self.recorder(pkt.raw)
        return out

    def close(self) -> None:
        self.closed = True

    def __enter__(self) -> MemoryLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def memory_pair(
    name_a: str, name_b: str, ident_a: tuple[int, int], ident_b: tuple[int, int]
) -> tuple[MemoryLink, MemoryLink]:
    """Two connected ends; ``ident_*`` = (source system, source component) of each sender."""
    a, b = MemoryLink(name_a, *ident_a), MemoryLink(name_b, *ident_b)
    a.peer, b.peer = b, a
    return a, b
