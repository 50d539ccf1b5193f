"""The .tlog source: pymavlink's log reader, decoded by the live decoder.

A tlog is a sequence of records: an 8-byte big-endian Unix timestamp in microseconds, then one
MAVLink packet (MAVLINK.md). pymavlink (``mavlink_connection(path)``) parses it robustly: corrupt
bytes come back as BAD_DATA messages and parsing resynchronises on the next packet start.

Timestamps are not covered by the packet CRC, so a flipped timestamp byte yields a valid packet
at a wrong time, and recorders' wall clocks step: ``replay.stamps.sanitize`` keeps the time the
core sees monotonic (damaged stamps dropped and counted, clock steps absorbed).

Speed: while the file is clean (each record an 8-byte stamp plus one whole, unsigned MAVLink 2
packet that pymavlink's ``decode`` accepts), records are cut out directly and handed to that
same ``decode``, skipping mavutil's byte-at-a-time receive loop. That is exactly what the
reader does on such records, so the messages and stamps are identical. At the first record
that is anything else (bad magic, flags, CRC, length, a MAVLink 1 packet, a cut-off end) the
rest of the file goes through ``mavlink_connection`` as before, positioned at that record with
the reader state a clean prefix leaves (see ``_resume``), so corrupt files are handled byte for
byte as pymavlink handles them.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

from mavlink_io._mav import BAD_DATA_ID, DIALECT, mavlink, mavutil, new_codec
from mavlink_io.decode import Decoder
from mavlink_io.samples import Sample
from replay.sources import SourceStats, _Counter
from replay.stamps import sanitize

_STAMP = struct.Struct(">Q")
_V2 = mavlink.PROTOCOL_MARKER_V2
_V2_OVERHEAD = mavlink.HEADER_LEN_V2 + 2  # header + CRC, unsigned
_MIN_RECORD = 8 + _V2_OVERHEAD


class _Fields:
    """What the Decoder reads of a pymavlink message, without its constructor: the fields
    as attributes (the same values: the constructors of types without char fields only
    assign them), the header getters and the type name. One subclass per message type
    (:func:`_holder`) assigns the fields straight from the unpacked payload tuple."""

    __slots__ = ("_sys", "_comp", "_timestamp")
    _mid = -1
    _type = ""

    def get_msgId(self) -> int:
        return self._mid

    def get_srcSystem(self) -> int:
        return self._sys

    def get_srcComponent(self) -> int:
        return self._comp

    def get_type(self) -> str:
        return self._type


def _holder(cls) -> type:
    """The _Fields subclass of pymavlink message class ``cls``: ``holder(t, sys, comp)`` with
    ``t`` the payload tuple in wire order, fields assigned in ``cls.orders``' order as
    ``MAVLink.decode`` reorders them."""
    names = list(cls.fieldnames)
    lines = [f"    self.{n} = t[{cls.orders[i]}]" for i, n in enumerate(names)]
    src = "def __init__(self, t, sys, comp):\n    self._sys = sys\n    self._comp = comp\n"
    ns: dict = {}
    exec(src + "\n".join(lines) + "\n", ns)  # generated once per type at import
    attrs = {"__slots__": tuple(names), "__init__": ns["__init__"]}
    attrs.update(_mid=cls.id, _type=cls.msgname)
    return type(f"_{cls.msgname}_fields", (_Fields,), attrs)


def _fast_types() -> dict[int, tuple]:
    """msg id -> what ``MAVLink.decode`` looks up per message, for the types without array
    fields (the telemetry we read); other ids go through ``decode`` itself. The last item is
    the field holder class for types without char fields, else None (pymavlink's own class
    is built: its constructor decodes the strings)."""
    out = {}
    for mid, cls in mavlink.mavlink_map.items():
        if sum(cls.lengths) != len(cls.lengths):
            continue
        has_str = "s" in cls.unpacker.format
        unp = cls.unpacker
        out[mid] = (cls, bytes((cls.crc_extra,)), unp.unpack, unp.unpack_from, unp.size)
        out[mid] += (tuple(cls.orders), None if has_str else _holder(cls))
    return out


_FAST = _fast_types() if not mavlink.MAVLINK_IGNORE_CRC and mavlink.mcrf4xx is not None else {}


class TlogSource:
    """A .tlog file. Recognised by extension, or by a valid packet after the first timestamp."""

    kind = "tlog"

    def __init__(self, path: Path, decoder: Decoder) -> None:
        self.path = Path(path)
        self._c = _Counter(self.path, self.kind, decoder)
        self._f = None  # the pymavlink reader's file, once the clean prefix has ended
        self._pos = 0  # bytes of the clean prefix consumed
        self._size = 0
        self._last = None  # last message of the clean prefix

    @staticmethod
    def sniff(head: bytes, path: Path) -> bool:
        if path.suffix.lower() == ".tlog":
            return True
        if len(head) < 8 + 12:
            return False
        codec = new_codec(0, 0)
        msgs = codec.parse_buffer(head[8:]) or ()
        return any(m.get_msgId() != BAD_DATA_ID for m in msgs)

    def _messages(self, conn) -> Iterator[tuple[int | None, object]]:
        while True:
            msg = conn.recv_msg()
            if msg is None:
                return
            if msg.get_msgId() == BAD_DATA_ID:
                yield None, msg
            else:
                # pymavlink stores seconds as float; microseconds < 2**53 round-trip exactly.
                yield round(msg._timestamp * 1e6) * 1000, msg

    def _clean_prefix(self, data: bytes) -> Iterator[tuple[int, object]]:
        """(t_ns, message) of the leading clean records; ``self._pos`` ends at the first
        record that is not one (``len(data)`` when the whole file is clean).

        Types without array fields are decoded here by the steps of ``MAVLink.decode`` for an
        unsigned MAVLink 2 packet (CRC with crc_extra, zero-padded payload, field order,
        NUL-stripped strings, the same message class and private fields); others by
        ``decode`` itself."""
        decode = new_codec(0, 0).decode
        error = mavlink.MAVError
        header = mavlink.MAVLink_header
        crc16 = mavlink.mcrf4xx  # fastcrc's CRC-16/MCRF4XX, what x25crc calls
        fast = _FAST
        unpack_stamp = _STAMP.unpack_from
        view = memoryview(data)  # CRC input without copies
        n = len(data)
        pos = 0
        last = None
        try:
            while pos + _MIN_RECORD <= n:
                p = pos + 8
                if data[p] != _V2 or data[p + 2] != 0:  # magic, incompat_flags
                    break
                mlen = data[p + 1]
                end = p + _V2_OVERHEAD + mlen
                if end > n:
                    break
                mid = data[p + 7] | (data[p + 8] << 8) | (data[p + 9] << 16)
                info = fast.get(mid)
                if info is None:
                    try:
                        msg = decode(bytearray(data[p:end]))
                    except error:
                        break
                else:
                    cls, extra, unpack, unpack_from, csize, order, holder = info
                    crc = data[end - 2] | (data[end - 1] << 8)
                    if crc16(extra, crc16(view[p + 1 : end - 2], 0xFFFF)) != crc:
                        break  # pymavlink's reader reports it as BAD_DATA
                    if mlen >= csize:  # decode() drops bytes past the known fields
                        t = unpack_from(data, p + 10)
                    else:  # MAVLink 2 trims trailing zeros: decode() pads them back
                        t = unpack(data[p + 10 : end - 2] + bytes(csize - mlen))
                    if holder is not None:
                        msg = holder(t, data[p + 5], data[p + 6])
                    else:
                        fields = [t[i] for i in order]
                        for i, v in enumerate(fields):
                            if isinstance(v, bytes):
                                fields[i] = v.rstrip(b"\x00")
                        msg = cls(*fields)
                        msgbuf = bytearray(data[p:end])
                        msg._signed = False
                        msg._msgbuf = msgbuf
                        msg._payload = msgbuf[6:-2]  # sic: decode() slices from 6
                        msg._crc = crc
                        msg._header = header(
                            mid, 0, data[p + 3], mlen, data[p + 4], data[p + 5], data[p + 6]
                        )
                (tusec,) = unpack_stamp(data, pos)
                ts = tusec * 1.0e-6  # as mavlogfile.pre_message computes it
                msg._timestamp = ts
                last = msg
                pos = end
                self._pos = pos
                yield round(ts * 1e6) * 1000, msg
        finally:
            self._pos = pos
            self._last = last

    def _resume(self, conn) -> None:
        """Put a fresh mavlink_connection in the state the clean prefix left it in."""
        if self._last is None:
            return
        conn.f.seek(self._pos)
        conn.first_byte = False  # auto_mavlink_version saw the first (MAVLink 2) packet
        conn.mav.expected_length = _V2_OVERHEAD  # as after decoding a MAVLink 2 packet
        conn._last_message = self._last
        conn._last_timestamp = self._last._timestamp

    def _all_messages(self) -> Iterator[tuple[int | None, object]]:
        data = self.path.read_bytes()
        self._pos = 0
        self._size = len(data)
        yield from self._clean_prefix(data)
        if self._pos == len(data):
            return
        try:
            conn = mavutil.mavlink_connection(str(self.path), dialect=DIALECT)
        except AttributeError:
            # pymavlink's mmap reader indexes the file first and fails on a file cut inside
            # its first packet; the plain log reader it builds on reads the file the same way.
            conn = mavutil.mavlogfile(str(self.path))
        self._f = conn.f
        try:
            self._resume(conn)
            yield from self._messages(conn)
            # Bytes left in the parser at end of file: the last packet was cut off.
            if conn.mav.buf_len() > 0:
                self._c.truncated += 1
        finally:
            conn.close()

    def samples(self) -> Iterator[Sample]:
        c = self._c
        decode = c.decoder.decode
        stamp = c.stamp
        for t_ns, msg in sanitize(self._all_messages(), c.stamps):
            stamp(t_ns)
            yield from decode(msg, t_ns)
        c.require_some()

    def position(self) -> int:
        """Bytes read so far (for progress bars)."""
        f = self._f
        if f is None:
            return self._pos
        return self._size if f.closed else f.tell()

    def stats(self) -> SourceStats:
        return self._c.stats()
