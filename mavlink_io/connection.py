"""Connection strings as users type them, and a MAVLink 2 link with an explicit identity.

Accepted forms (MAVLINK.md):

    udp:14550                 -> listen on 0.0.0.0:14550 (pymavlink itself rejects this form)
    udp:HOST:PORT, udpin:[HOST:]PORT   -> listen (UDP_IN)
    udpout:HOST:PORT          -> send to HOST:PORT, receive the replies (UDP_OUT)
    tcp:HOST:PORT             -> TCP client;   tcpin:[HOST:]PORT -> TCP server
    /dev/ttyACM0:57600, serial:/dev/ttyUSB0:921600, COM3:57600 -> serial device at BAUD

``MavlinkLink`` owns one pymavlink connection, built with the source system/component the
caller passes (never pymavlink's 255/0 defaults) and the ardupilotmega dialect. A link that
fails (a serial adapter unplugged, a TCP peer gone) raises MavlinkIOError from ``recv`` or
``send``; the caller decides what to do (the live monitor reopens it, companion/live_link.py).
pymavlink itself would not say so for TCP: its client prints "EOF on TCP socket" and returns
nothing for ever, its server keeps reading a closed connection; both are hooked here.
"""

from __future__ import annotations

import contextlib
import select
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

from mavlink_io.errors import ConnectionStringError, MavlinkIOError

DEFAULT_BAUD = 115200
# A listening UDP link sends to every peer it has heard; one silent this long (wall s) is
# dropped, at least one kept: when the autopilot's source port changes (its link or a router
# restarted), the old port stops getting our packets (pymavlink's default: never, a set that
# grows with every restart).
UDP_PEER_TIMEOUT_S = 5.0


class LinkKind(Enum):
    UDP_IN = "udpin"
    UDP_OUT = "udpout"
    TCP = "tcp"
    TCP_IN = "tcpin"
    SERIAL = "serial"


@dataclass(frozen=True)
class LinkSpec:
    """A parsed connection string. ``host``/``port`` for network kinds, ``device``/``baud``
    for SERIAL."""

    kind: LinkKind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def pymavlink_device(self) -> str:
        """The string pymavlink's mavlink_connection() understands."""
        if self.kind is LinkKind.SERIAL:
            return self.device
        return f"{self.kind.value}:{self.host}:{self.port}"

    def __str__(self) -> str:
        if self.kind is LinkKind.SERIAL:
            return f"serial:{self.device}:{self.baud}"
        return self.pymavlink_device()


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that is free now (the OS picks it), for a link to listen on in
    tests and SITL sessions; another process may take it before it is bound."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _port(text: str, raw: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 65535:
        raise ConnectionStringError(
            f"connection string {raw!r}: port {text!r} is not a number in 1..65535"
        )
    return int(text)


def _host_port(rest: str, raw: str, default_host: str | None) -> tuple[str, int]:
    parts = rest.split(":")
    if len(parts) == 1 and default_host is not None:
        return default_host, _port(parts[0], raw)
    if len(parts) != 2 or not parts[0]:
        need = "[HOST:]PORT" if default_host is not None else "HOST:PORT"
        raise ConnectionStringError(f"connection string {raw!r}: expected {need} after the scheme")
    return parts[0], _port(parts[1], raw)


def _serial(rest: str, raw: str) -> LinkSpec:
    device, sep, baud = rest.rpartition(":")
    if not sep:
        device, baud = rest, str(DEFAULT_BAUD)
    if not device:
        raise ConnectionStringError(f"connection string {raw!r}: serial device missing")
    if not baud.isdigit() or int(baud) <= 0:
        raise ConnectionStringError(
            f"connection string {raw!r}: baud {baud!r} is not a positive integer"
        )
    return LinkSpec(LinkKind.SERIAL, device=device, baud=int(baud))


def parse_connection_string(text: str) -> LinkSpec:
    """Parse what a user typed into a LinkSpec; ConnectionStringError says what is wrong."""
    raw = text
    text = text.strip()
    if not text:
        raise ConnectionStringError("connection string is empty; expected e.g. udp:14550")
    scheme, sep, rest = text.partition(":")
    scheme_l = scheme.lower()
    if scheme_l in ("udp", "udpin"):
        host, port = _host_port(rest, raw, "0.0.0.0")
        return LinkSpec(LinkKind.UDP_IN, host, port)
    if scheme_l == "udpout":
        host, port = _host_port(rest, raw, None)
        return LinkSpec(LinkKind.UDP_OUT, host, port)
    if scheme_l == "tcp":
        host, port = _host_port(rest, raw, None)
        return LinkSpec(LinkKind.TCP, host, port)
    if scheme_l == "tcpin":
        host, port = _host_port(rest, raw, "0.0.0.0")
        return LinkSpec(LinkKind.TCP_IN, host, port)
    if scheme_l == "serial":
        return _serial(rest, raw)
    if text.startswith("/") or scheme.upper().startswith("COM"):
        return _serial(text, raw)
    raise ConnectionStringError(
        f"connection string {raw!r}: unknown scheme {scheme!r}; expected udp:PORT, "
        "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or /dev/DEVICE:BAUD"
    )


Recorder = Callable[[bytes], None]


def _ignore(_msg) -> None:
    pass


def _peer_gone() -> None:
    raise ConnectionError("the TCP peer closed the connection")


def _tcpin_recv(conn):
    """pymavlink's tcpin recv, raising when the accepted peer is gone: it would read the
    closed socket for ever (EOF) or drop it and listen again without a word (reset)."""
    inner = conn.recv

    def recv(n=None):
        had_peer = conn.port is not None
        data = inner(n)
        # b"" from a readable socket: EOF; port None: pymavlink dropped it on an error (reset)
        if had_peer and ((isinstance(data, bytes) and not data) or conn.port is None):
            raise ConnectionError("the TCP peer closed the connection")
        return data

    return recv


def _tcpin_write(conn):
    """pymavlink's tcpin write, raising when it found the peer gone (it drops the connection
    and goes back to listening without a word)."""
    inner = conn.write

    def write(buf):
        had_peer = conn.port is not None
        inner(buf)
        if had_peer and conn.port is None:
            raise ConnectionError("the TCP peer closed the connection")

    return write


class MavlinkLink:
    """One open MAVLink 2 link. ``send`` typed messages, ``recv`` Packets.

    ``recorder`` is called with the raw bytes of every packet sent and received (e.g. a
    TlogWriter). Not thread-safe: one loop owns a link.
    """

    def __init__(
        self,
        spec: LinkSpec | str,
        source_system: int,
        source_component: int,
        recorder: Recorder | None = None,
    ) -> None:
        from mavlink_io._mav import DIALECT, mavutil

        self.spec = parse_connection_string(spec) if isinstance(spec, str) else spec
        for name, v in (("source_system", source_system), ("source_component", source_component)):
            if not 1 <= v <= 255:
                raise MavlinkIOError(f"{name}={v}: expected 1..255")
        try:
            self._conn = mavutil.mavlink_connection(
                self.spec.pymavlink_device(),
                baud=self.spec.baud or DEFAULT_BAUD,
                source_system=source_system,
                source_component=source_component,
                dialect=DIALECT,
                retries=1,
                udp_timeout=UDP_PEER_TIMEOUT_S,
            )
        except Exception as exc:  # pymavlink raises OSError, ValueError, serial errors...
            raise MavlinkIOError(f"cannot open MAVLink link {self.spec}: {exc}") from exc
        self._conn.mav.robust_parsing = True
        # pymavlink's own bookkeeping of every message received (the last one of each type
        # per system, sequence numbers per system/component, every PARAM_VALUE by name) is
        # never read here, and grows with every identity and name a noisy or hostile link
        # makes up: tens of MB under fuzzing. The Decoder counts what we need.
        self._conn.post_message = _ignore
        if self.spec.kind is LinkKind.TCP:
            self._conn.handle_eof = self._conn.handle_disconnect = _peer_gone
        elif self.spec.kind is LinkKind.TCP_IN:
            self._conn.recv, self._conn.write = _tcpin_recv(self._conn), _tcpin_write(self._conn)
        self.recorder = recorder
        self.packets_sent = 0
        self.packets_received = 0

    # -- identity ---------------------------------------------------------------------------
    @property
    def source_system(self) -> int:
        return self._conn.mav.srcSystem

    def set_source_system(self, system_id: int) -> None:
        """Adopt the autopilot's system id once learnt (both places pymavlink keeps it)."""
        self._conn.source_system = system_id
        self._conn.mav.srcSystem = system_id

    def setup_signing(self, key: bytes, sign_outgoing: bool = True, allow_unsigned: bool = False):
        """MAVLink 2 signing with a 32-byte key; see mavlink_io/signing.py."""
        from mavlink_io.signing import apply_signing

        apply_signing(self._conn.mav, key, sign_outgoing, allow_unsigned)

    # -- I/O --------------------------------------------------------------------------------
    def send(self, msg) -> bytes:
        """Encode a typed message (mavlink_io/messages.py) with this link's identity and send."""
        from mavlink_io._mav import encode
        from mavlink_io.wire import to_pymavlink

        buf = encode(self._conn.mav, to_pymavlink(msg))
        self.send_raw(buf)
        return buf

    def send_raw(self, data: bytes, record: bool = True) -> None:
        """Write bytes as they are (fault injection writes garbage through here)."""
        try:
            self._conn.write(data)
        except OSError as exc:  # serial.SerialException is an OSError too
            raise MavlinkIOError(f"MAVLink link {self.spec} failed: {exc}") from exc
        self.packets_sent += 1
        if record and self.recorder is not None:
            self.recorder(data)

    def recv(self, timeout_s: float = 0.0, max_packets: int = 256) -> list:
        """Packets available now, waiting up to ``timeout_s`` for the first one."""
        from mavlink_io.wire import packet_from_pymavlink

        fd = getattr(self._conn, "fd", None)
        if timeout_s > 0 and fd is not None:
            with contextlib.suppress(OSError, ValueError):
                select.select([fd], [], [], timeout_s)
        out = []
        while len(out) < max_packets:
            try:
                py = self._conn.recv_msg()
            except (OSError, ConnectionError) as exc:
                raise MavlinkIOError(f"MAVLink link {self.spec} failed: {exc}") from exc
            if py is None:
                break
            pkt = packet_from_pymavlink(py)
            out.append(pkt)
            self.packets_received += 1
            if self.recorder is not None and not pkt.bad:
                self.recorder(pkt.raw)
        return out

    def close(self) -> None:
        # closing twice or a dead serial port: nothing left to release
        with contextlib.suppress(Exception):
            self._conn.close()

    def __enter__(self) -> MavlinkLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
