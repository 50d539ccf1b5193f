"""MAVLink 2 signing for the autopilot emulator, as ArduPilot behaves with signing enabled.

With a key, everything the emulator sends is signed (one signing state for the encoder, so the
timestamp grows by one per packet as pymavlink and the C library do) and each link's parser
accepts only packets whose signature verifies with the same key and whose timestamp is newer
than the last one seen on that (link id, system, component) stream: pymavlink's rule, with no
``allow_unsigned_callback``, so nothing unsigned gets through (ArduPilot lets RADIO_STATUS pass
unsigned; no radio speaks here). pymavlink turns a refused packet into BAD_DATA with the reason
"Invalid signature"; :meth:`SigningGate.rejected` sorts those into unsigned and bad-signature.

One difference from ArduPilot is repaired: pymavlink stores a packet's timestamp as the stream's
latest BEFORE checking the signature, so one packet signed with a wrong key and a later
timestamp, under the companion's (link, system, component), would lock the real companion out
until its own timestamps caught up. ArduPilot (the C library) only keeps the timestamp of a
packet whose signature verified; :meth:`SigningGate.packets` restores the stream's timestamp
after each refused packet, so the emulator does the same.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from mavlink_io.connection import MavlinkLink
from mavlink_io.signing import sign_encoder
from mavlink_io.wire import Encoder, Packet

_REFUSED = "Invalid signature"  # pymavlink's MAVError text for a packet signing refused
_V1, _V2 = 0xFE, 0xFD
_IFLAG_SIGNED = 0x01


def _header(raw: bytes) -> tuple[int, int, int] | None:
    """(system, component, message id) from a packet's raw bytes, None if too short."""
    if raw[:1] == bytes([_V2]) and len(raw) >= 10:
        return raw[5], raw[6], raw[7] | raw[8] << 8 | raw[9] << 16
    if raw[:1] == bytes([_V1]) and len(raw) >= 6:
        return raw[3], raw[4], raw[5]
    return None


def _stream(raw: bytes) -> tuple[int, int, int] | None:
    """(link id, system, component) of a signed MAVLink 2 packet, None if unsigned."""
    if raw[:1] != bytes([_V2]) or len(raw) < 12 + 13 or not raw[2] & _IFLAG_SIGNED:
        return None
    return raw[-13], raw[5], raw[6]


class SigningGate:
    """Signing on an emulator's encoder and links, and the count of what it refused.

    ``key`` None: disabled, nothing changes (unsigned packets accepted, nothing signed).
    ``on_event(kind, detail)`` hears the first refusal of each kind (not every one: a
    companion without the key would flood the console at telemetry rate).
    """

    def __init__(
        self,
        key: bytes | None,
        encoder: Encoder,
        links: Sequence[MavlinkLink],
        on_event: Callable[[str, str], None] | None = None,
    ) -> None:
        self.enabled = key is not None
        self.rejected_unsigned = 0
        self.rejected_bad_signature = 0
        self._on_event = on_event
        self._good: dict[int, dict[tuple[int, int, int], int | None]] = {}
        if key is None:
            return
        sign_encoder(encoder, key)
        for link in links:
            link.setup_signing(key, sign_outgoing=True, allow_unsigned=False)

    def packets(self, link: MavlinkLink) -> list[Packet]:
        """What ``link`` has received now, as ``link.recv(0.0)``; with signing on, read one
        packet at a time so a refused one cannot move its stream's replay timestamp."""
        if not self.enabled:
            return link.recv(0.0)
        streams = link._conn.mav.signing.stream_timestamps  # mavlink_io's parser state
        good = self._good.setdefault(id(link), {})
        out = []
        while batch := link.recv(0.0, max_packets=1):
            pkt = batch[0]
            key = _stream(pkt.raw)
            if key is not None and not pkt.bad:
                good[key] = streams.get(key)
            elif key is not None and _REFUSED in pkt.reason:
                if good.get(key) is None:
                    streams.pop(key, None)
                else:
                    streams[key] = good[key]
            out.append(pkt)
        return out

    def rejected(self, pkt: Packet) -> bool:
        """True (and counted) when ``pkt`` is a packet signing refused; False for any other
        packet, including corrupt bytes, which are not signing's business."""
        if not (self.enabled and pkt.bad and _REFUSED in pkt.reason):
            return False
        raw = pkt.raw
        signed = raw[:1] == bytes([_V2]) and len(raw) > 2 and bool(raw[2] & _IFLAG_SIGNED)
        if signed:
            self.rejected_bad_signature += 1
            first, kind = self.rejected_bad_signature == 1, "bad signature (wrong key or replay)"
        else:
            self.rejected_unsigned += 1
            first, kind = self.rejected_unsigned == 1, "unsigned"
        if first and self._on_event is not None:
            head = _header(raw)
            src = f" from {head[0]}/{head[1]} msg {head[2]}" if head else ""
            self._on_event("signing", f"dropped {kind} packet{src}; counting the rest")
        return True
