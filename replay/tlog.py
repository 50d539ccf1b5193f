"""The .tlog source: pymavlink's log reader, decoded by the live decoder.

A tlog is a sequence of records: an 8-byte big-endian Unix timestamp in microseconds, then one
MAVLink packet (MAVLINK.md). pymavlink (``mavlink_connection(path)``) parses it robustly: corrupt
bytes come back as BAD_DATA messages and parsing resynchronises on the next packet start.

Timestamps are not covered by the packet CRC, so a flipped timestamp byte yields a valid packet
at a wrong time, and recorders' wall clocks step: ``replay.stamps.sanitize`` keeps the time the
core sees monotonic (damaged stamps dropped and counted, clock steps absorbed).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from mavlink_io._mav import BAD_DATA_ID, DIALECT, mavutil, new_codec
from mavlink_io.decode import Decoder
from mavlink_io.samples import Sample
from replay.sources import SourceStats, _Counter
from replay.stamps import sanitize


class TlogSource:
    """A .tlog file. Recognised by extension, or by a valid packet after the first timestamp."""

    kind = "tlog"

    def __init__(self, path: Path, decoder: Decoder) -> None:
        self.path = Path(path)
        self._c = _Counter(self.path, self.kind, decoder)
        self._f = None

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

    def samples(self) -> Iterator[Sample]:
        c = self._c
        decode = c.decoder.decode
        conn = mavutil.mavlink_connection(str(self.path), dialect=DIALECT)
        self._f = conn.f
        try:
            for t_ns, msg in sanitize(self._messages(conn), c.stamps):
                c.stamp(t_ns)
                yield from decode(msg, t_ns)
            # Bytes left in the parser at end of file: the last packet was cut off.
            if conn.mav.buf_len() > 0:
                c.truncated += 1
        finally:
            conn.close()
        c.require_some()

    def position(self) -> int:
        """Bytes read so far (for progress bars)."""
        f = self._f
        return 0 if f is None or f.closed else f.tell()

    def stats(self) -> SourceStats:
        return self._c.stats()
