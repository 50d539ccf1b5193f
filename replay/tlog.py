"""The .tlog source: pymavlink's log reader, decoded by the live decoder.

A tlog is a sequence of records: an 8-byte big-endian Unix timestamp in microseconds, then one
MAVLink packet (MAVLINK.md). pymavlink (``mavlink_connection(path)``) parses it robustly: corrupt
bytes come back as BAD_DATA messages and parsing resynchronises on the next packet start.

Timestamps are not covered by the packet CRC, so a flipped timestamp byte yields a valid packet
at a wrong time. A timestamp earlier than the previous one, or more than ``MAX_JUMP_S`` later,
is counted in ``bad_records`` and its packet skipped: the core needs monotonic time and a replay
must not jump days ahead on one bad byte.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from mavlink_io._mav import BAD_DATA_ID, DIALECT, mavutil, new_codec
from mavlink_io.decode import Decoder
from mavlink_io.samples import Sample
from replay.sources import SourceStats, _Counter

MAX_JUMP_S = 24 * 3600.0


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

    def samples(self) -> Iterator[Sample]:
        c = self._c
        decode = c.decoder.decode
        conn = mavutil.mavlink_connection(str(self.path), dialect=DIALECT)
        self._f = conn.f
        last_us: int | None = None
        max_jump_us = int(MAX_JUMP_S * 1e6)
        try:
            while True:
                msg = conn.recv_msg()
                if msg is None:
                    break
                # pymavlink stores seconds as float; microseconds < 2**53 round-trip exactly.
                t_us = round(msg._timestamp * 1e6)
                if msg.get_msgId() == BAD_DATA_ID:
                    # Stamp garbage with the last good time: it only feeds the counters.
                    t_us = t_us if last_us is None else last_us
                elif last_us is not None and not 0 <= t_us - last_us <= max_jump_us:
                    c.bad_records += 1
                    continue
                else:
                    last_us = t_us
                t_ns = t_us * 1000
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
