"""MAVLink .tlog files: each packet preceded by its 8-byte big-endian Unix time in microseconds."""

from __future__ import annotations

import struct
import time
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from mavlink_io.wire import Packet, PacketParser

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Append packets to a .tlog. ``clock_us`` gives the stamp (default: wall clock)."""

    def __init__(self, path: str | Path | BinaryIO, clock_us=None) -> None:
        if isinstance(path, str | Path):
            self._f: BinaryIO = open(path, "wb")  # noqa: SIM115 - closed by close()
            self._owns = True
        else:
            self._f, self._owns = path, False
        self._clock_us = clock_us or (lambda: time.time_ns() // 1000)
        self.packets = 0

    def __call__(self, raw: bytes) -> None:
        self.write(raw)

    def write(self, raw: bytes, t_us: int | None = None) -> None:
        self._f.write(_STAMP.pack(self._clock_us() if t_us is None else t_us) + raw)
        self.packets += 1

    def flush(self) -> None:
        """Hand what is buffered to the OS (it survives the process being killed)."""
        self._f.flush()

    def close(self) -> None:
        self._f.flush()
        if self._owns:
            self._f.close()


def read_tlog(f: BinaryIO) -> Iterator[tuple[int, Packet]]:
    """(t_us, Packet) per record; a corrupt record comes back as a ``bad`` Packet.

    Reads record by record: after the stamp, the MAVLink header says how long the packet is.
    """
    parser = PacketParser()
    while True:
        stamp = f.read(8)
        if len(stamp) < 8:
            return
        (t_us,) = _STAMP.unpack(stamp)
        head = f.read(3)
        if len(head) < 3:
            return
        if head[0] == 0xFD:
            size = 12 + head[1] + (13 if head[2] & 1 else 0)
        elif head[0] == 0xFE:
            size = 8 + head[1]
        else:
            yield t_us, Packet(head, -1, "BAD_DATA", 0, 0, True, "bad magic in tlog record")
            continue
        body = f.read(size - 3)
        for pkt in parser.feed(head + body):
            yield t_us, pkt
