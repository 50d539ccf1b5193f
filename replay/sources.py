"""Log sources: one factory, ``make_source(path)``, over an explicit registry of formats.

A source turns one recorded log into the typed samples of ``mavlink_io.samples``, stamped with
the LOG time in integer nanoseconds, in the order they were recorded (the order the live
monitor saw them). Decoding goes through ``mavlink_io.decode.Decoder``, the same decoder the live
app runs, so replay sees exactly what the live monitor saw.

Corrupt input is counted, never raised: BAD_DATA from the byte parser (bad CRC, bad length,
garbage), unknown message ids, a truncated last packet, MCAP chunks that cannot be decompressed
or split. A file that yields no MAVLink message at all (empty, foreign) raises
:class:`replay.errors.LogFormatError` with one line naming the file and what was expected.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from mavlink_io.decode import Decoder, EstimatorMapping
from mavlink_io.samples import Sample
from replay.errors import LogFormatError
from replay.stamps import StampStats

MCAP_MAGIC = b"\x89MCAP0\r\n"
SNIFF_BYTES = 64 * 1024


@dataclass(frozen=True)
class SourceStats:
    """What a source read, after iteration. ``bad_packets`` is the total a report shows:
    parser BAD_DATA + unknown ids + truncated packets + undecodable records/chunks."""

    path: str
    kind: str
    messages: int  # well-formed MAVLink messages decoded
    samples: int  # typed samples produced
    bad_data: int  # BAD_DATA from the parser (CRC, length, garbage)
    crc_errors: int  # the CRC subset of bad_data
    unknown_messages: int  # ids not in the dialect (often a corrupted header)
    truncated: int  # 1 if the file ends inside a packet/record
    bad_records: int  # container-level losses (MCAP chunk/record, bad JSON, damaged stamps)
    clock_steps: int  # recorder clock steps absorbed (replay.stamps), not losses
    reordered: int  # stamps slightly before their predecessor, clamped
    first_t_ns: int | None
    last_t_ns: int | None

    @property
    def bad_packets(self) -> int:
        return self.bad_data + self.unknown_messages + self.truncated + self.bad_records

    @property
    def duration_s(self) -> float:
        if self.first_t_ns is None or self.last_t_ns is None:
            return 0.0
        return (self.last_t_ns - self.first_t_ns) / 1e9

    def to_json_dict(self) -> dict:
        return {
            "path": self.path,
            "kind": self.kind,
            "messages": self.messages,
            "samples": self.samples,
            "bad_packets": self.bad_packets,
            "bad_data": self.bad_data,
            "crc_errors": self.crc_errors,
            "unknown_messages": self.unknown_messages,
            "truncated": self.truncated,
            "bad_records": self.bad_records,
            "clock_steps": self.clock_steps,
            "reordered": self.reordered,
            "duration_s": self.duration_s,
        }


class LogSource(Protocol):
    """A recorded log. ``samples()`` may be called once; ``stats()`` is final after it."""

    path: Path
    kind: str

    def samples(self) -> Iterator[Sample]:
        """Typed samples in recorded order, ``t_ns`` = log time (int ns)."""
        ...

    def stats(self) -> SourceStats: ...

    def position(self) -> int:
        """Bytes of the file consumed so far (progress bars)."""
        ...


class SourceFormat(Protocol):
    """A registry entry: recognises a file by its first bytes and opens it."""

    @staticmethod
    def sniff(head: bytes, path: Path) -> bool: ...

    def __call__(self, path: Path, decoder: Decoder) -> LogSource: ...


class _Counter:
    """Shared bookkeeping for sources: decoder counters plus container-level ones."""

    def __init__(self, path: Path, kind: str, decoder: Decoder) -> None:
        self.path = path
        self.kind = kind
        self.decoder = decoder
        self.truncated = 0
        self.bad_records = 0
        self.stamps = StampStats()
        self.first_t_ns: int | None = None
        self.last_t_ns: int | None = None

    def stamp(self, t_ns: int) -> None:
        if self.first_t_ns is None:
            self.first_t_ns = t_ns
        self.last_t_ns = t_ns

    def stats(self) -> SourceStats:
        d = self.decoder.stats
        good = d.messages - d.bad_data - d.unknown_messages
        return SourceStats(
            path=str(self.path),
            kind=self.kind,
            messages=good,
            samples=d.samples,
            bad_data=d.bad_data,
            crc_errors=d.crc_errors,
            unknown_messages=d.unknown_messages,
            truncated=self.truncated,
            bad_records=self.bad_records + self.stamps.dropped,
            clock_steps=self.stamps.steps,
            reordered=self.stamps.reordered,
            first_t_ns=self.first_t_ns,
            last_t_ns=self.last_t_ns,
        )

    def require_some(self) -> None:
        """Raise LogFormatError when nothing in the file was MAVLink."""
        d = self.decoder.stats
        if d.messages - d.bad_data - d.unknown_messages <= 0:
            raise LogFormatError(
                f"{self.path}: no MAVLink message found; expected a {self.kind} log "
                f"({d.bad_data + self.bad_records} undecodable packet(s) or record(s))"
            )


# The registry: format name -> "module:Class" (imported on first use, so that importing this
# module does not import the mcap package). Order matters: the first format whose sniff()
# accepts the file's head wins; tlog is last as it has no magic number (recognised by parsing).
SOURCES: dict[str, str] = {
    "mcap": "replay.mcap_source:McapSource",
    "tlog": "replay.tlog:TlogSource",
}


def source_format(kind: str) -> SourceFormat:
    """The registered class of format ``kind``."""
    import importlib

    mod, cls = SOURCES[kind].split(":")
    return getattr(importlib.import_module(mod), cls)


def make_source(path: str | Path, mapping: EstimatorMapping | None = None) -> LogSource:
    """Open ``path`` as whichever registered format recognises it.

    ``mapping`` says where the estimator outputs are on the wire (default: ACT_CTE/ACT_HE).
    Raises LogFormatError for a missing, empty or foreign file.
    """
    path = Path(path)
    if not path.is_file():
        raise LogFormatError(f"{path}: log file not found")
    with path.open("rb") as f:
        head = f.read(SNIFF_BYTES)
    if not head:
        raise LogFormatError(f"{path}: empty file; expected a .tlog or .mcap MAVLink log")
    for kind in SOURCES:
        fmt = source_format(kind)
        if fmt.sniff(head, path):
            return fmt(path, Decoder(mapping))
    raise LogFormatError(
        f"{path}: not a MAVLink log; expected MCAP magic {MCAP_MAGIC!r} or tlog records "
        f"(8-byte big-endian microsecond timestamp + MAVLink packet), found {head[:8]!r}"
    )
