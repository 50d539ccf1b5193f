"""The MCAP source: MAVLink recorded in MCAP, read with the ``mcap`` package.

Two layouts are understood (MAVLINK.md: no registered MAVLink encoding exists):

- raw packets: channels with message encoding ``mavlink``; each message holds the bytes of one or
  more packets, ``log_time`` the receive time in ns. Lossless, CRC-checked per packet. Preferred
  whenever the file has such a channel.
- decoded messages: channels with message encoding ``json`` whose schema is named
  ``mavlink.<MSGNAME>`` (or whose topic ends in ``/<MSGNAME>``, or whose JSON carries
  ``mavpackettype``, as pymavlink's ``to_dict``); optional ``sysid``/``compid`` keys.

The container is read as a stream, chunk by chunk, in file order (the order the recorder got
them), so a truncated file yields everything before the cut. A chunk that cannot be
decompressed or split, or whose CRC does not match, is skipped and its messages counted in
``bad_records``: MAVLink's own CRC would catch a damaged packet, but not a damaged log time.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk

from mavlink_io._mav import mavlink
from mavlink_io.decode import Decoder
from mavlink_io.samples import Sample
from replay.sources import MCAP_MAGIC, SourceStats, _Counter
from replay.stamps import sanitize

RAW_ENCODING = "mavlink"
JSON_ENCODING = "json"
JSON_SCHEMA_PREFIX = "mavlink."
# A corrupt length field must not make us allocate gigabytes.
RECORD_SIZE_LIMIT = 256 * 2**20

_CLASS_BY_NAME = {cls.msgname: cls for cls in mavlink.mavlink_map.values()}


def message_from_json(obj: dict, name: str | None):
    """A pymavlink message rebuilt from its JSON form; None when it cannot be."""
    name = obj.get("mavpackettype", name)
    cls = _CLASS_BY_NAME.get(name) if isinstance(name, str) else None
    if cls is None:
        return None
    fields = {}
    for k, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        if k in obj:
            v = obj[k]
            # pymavlink's constructors take char arrays as bytes; to_dict() made them str.
            fields[k] = (
                v.encode("ascii", "replace") if ftype == "char" and isinstance(v, str) else v
            )
    try:
        msg = cls(**fields)
    except (TypeError, ValueError):
        return None
    msg._header.srcSystem = int(obj.get("sysid", 0) or 0)
    msg._header.srcComponent = int(obj.get("compid", 0) or 0)
    return msg


class McapSource:
    """An MCAP file holding MAVLink (raw packets and/or JSON-decoded messages)."""

    kind = "mcap"

    def __init__(self, path: Path, decoder: Decoder) -> None:
        self.path = Path(path)
        self._c = _Counter(self.path, self.kind, decoder)
        self._raw: set[int] = set()
        self._json: dict[int, str | None] = {}  # channel id -> message name (None: from JSON)
        self._schemas: dict[int, Schema] = {}
        self._f = None
        # From the summary when the file has one: does any raw channel hold messages?
        self._raw_in_summary: bool | None = None

    @staticmethod
    def sniff(head: bytes, path: Path) -> bool:
        return head.startswith(MCAP_MAGIC)

    # -- channels ---------------------------------------------------------------------------
    def _register(self, ch: Channel) -> None:
        enc = ch.message_encoding.lower()
        if enc == RAW_ENCODING:
            self._raw.add(ch.id)
            return
        if enc != JSON_ENCODING:
            return
        schema = self._schemas.get(ch.schema_id)
        name = None
        if schema is not None and schema.name.startswith(JSON_SCHEMA_PREFIX):
            name = schema.name[len(JSON_SCHEMA_PREFIX) :]
        elif ch.topic.rsplit("/", 1)[-1] in _CLASS_BY_NAME:
            name = ch.topic.rsplit("/", 1)[-1]
        elif schema is not None and schema.name:
            return  # some other JSON topic (e.g. our own monitor output): not MAVLink
        self._json[ch.id] = name

    def _prefer_raw(self) -> bool:
        if self._raw_in_summary is not None:
            return self._raw_in_summary
        return bool(self._raw)  # no summary (truncated file): any raw channel seen so far

    def _read_summary(self, f) -> None:
        try:
            summary = make_reader(f).get_summary()
        except Exception:  # noqa: BLE001 - damaged or missing summary: stream without it
            summary = None
        finally:
            f.seek(0)
        if summary is None or summary.statistics is None:
            return
        counts = summary.statistics.channel_message_counts
        self._raw_in_summary = any(
            ch.message_encoding.lower() == RAW_ENCODING and counts.get(cid, 0) > 0
            for cid, ch in summary.channels.items()
        )

    # -- reading ----------------------------------------------------------------------------
    def _item(self, m: Message):
        """(log_time, (is_raw, bytes or pymavlink message)) of a MAVLink message; None else."""
        if m.channel_id in self._raw:
            return m.log_time, (True, m.data)
        if m.channel_id not in self._json or self._prefer_raw():
            return None  # raw packets win when both are present: JSON would double-feed
        try:
            obj = json.loads(m.data)
        except ValueError:
            obj = None
        name = self._json[m.channel_id]
        msg = message_from_json(obj, name) if isinstance(obj, dict) else None
        if msg is None:
            if isinstance(obj, dict) and "mavpackettype" not in obj and not name:
                return None  # an unnamed JSON channel that is not MAVLink after all
            self._c.bad_records += 1
            return None
        return m.log_time, (False, msg)

    def _records(self, records) -> Iterator[tuple[int, tuple]]:
        for r in records:
            if isinstance(r, Schema):
                self._schemas[r.id] = r
            elif isinstance(r, Channel):
                self._register(r)
            elif isinstance(r, Message):
                item = self._item(r)
                if item is not None:
                    yield item

    def _stream(self, f) -> Iterator[tuple[int, tuple]]:
        """MAVLink messages in file order; container damage counted."""
        c = self._c
        reader = StreamReader(f, emit_chunks=True, record_size_limit=RECORD_SIZE_LIMIT)
        records = reader.records
        while True:
            try:
                r = next(records)
            except StopIteration:
                return
            except Exception:  # noqa: BLE001 - any container damage ends the readable part
                # EndOfFile, struct errors, bad magic or lengths: the rest is unreadable.
                c.truncated += 1
                return
            if isinstance(r, Chunk):
                inner, lost = _split_chunk(r)
                if inner is None:
                    c.bad_records += lost
                    continue
                yield from self._records(inner)
            elif isinstance(r, Footer):
                return
            else:
                yield from self._records((r,))

    def samples(self) -> Iterator[Sample]:
        c = self._c
        decoder = c.decoder
        with self.path.open("rb") as f:
            self._f = f
            self._read_summary(f)
            for t_ns, (is_raw, x) in sanitize(self._stream(f), c.stamps):
                c.stamp(t_ns)
                if is_raw:
                    yield from decoder.decode_bytes(x, t_ns)
                else:
                    yield from decoder.decode(x, t_ns)
        c.require_some()

    def position(self) -> int:
        """Bytes read so far (for progress bars)."""
        f = self._f
        return 0 if f is None or f.closed else f.tell()

    def stats(self) -> SourceStats:
        return self._c.stats()


def _split_chunk(chunk: Chunk) -> tuple[list | None, int]:
    """(records, lost): the chunk's records, or None and how many messages were lost when it
    cannot be decompressed, split, or its CRC does not match (then even the log times, which
    no MAVLink CRC covers, are suspect, so nothing in it is used)."""
    try:
        return breakup_chunk(chunk, validate_crc=True), 0
    except CRCValidationError:
        pass
    except Exception:  # noqa: BLE001 - zstd/lz4/struct errors all mean "unreadable chunk"
        return None, 1
    try:
        records = breakup_chunk(chunk, validate_crc=False)
    except Exception:  # noqa: BLE001
        return None, 1
    return None, max(1, sum(isinstance(r, Message) for r in records))
