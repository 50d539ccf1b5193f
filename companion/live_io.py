"""Recorders of the live driver (companion/app.py): the link's traffic with the driver clock's
time, to a tlog or an MCAP file.

Flush policy (a monitor killed with SIGKILL must leave readable files): the live loop calls
``flush()`` at least every 0.5 s, so a kill loses at most that much of the recording and
everything before it is in the file. The MCAP is written without chunks for the same reason:
a chunk reaches the file only when it is full (1 MB by default, minutes of telemetry). Readers
(mavlink_io.tlog, replay.mcap_source) read a file cut anywhere up to its last whole record.
"""

from __future__ import annotations

from pathlib import Path


def keep_previous(path: str | Path) -> Path | None:
    """Move an existing output out of the way before a run writes ``path``: a monitor
    restarted after a crash (systemd ``Restart=on-failure``) must not overwrite the record of
    the run that crashed. ``run.tlog`` becomes ``run.1.tlog`` (then ``.2``, ...: the lowest
    number free, so numbers grow with age order). Returns the new name, None if nothing was
    there."""
    p = Path(path)
    if not p.exists():
        return None
    n = 1
    while (q := p.with_name(f"{p.stem}.{n}{p.suffix}")).exists():
        n += 1
    p.rename(q)
    return q


class TlogRecorder:
    """mavlink_io's TlogWriter stamped with Unix time at start + driver clock (us)."""

    def __init__(self, writer, epoch_ns: int) -> None:
        self._w = writer
        self._epoch_ns = epoch_ns

    def write(self, raw: bytes, t_ns: int) -> None:
        self._w.write(raw, (self._epoch_ns + t_ns) // 1000)

    def flush(self) -> None:
        self._w.flush()

    def close(self) -> None:
        self._w.close()


class McapRecorder:
    """Raw packets, sent and received, on MCAP channel ``/mavlink/raw`` with message encoding
    ``mavlink`` and log time = Unix ns at start + driver clock (the lossless layout
    replay/mcap_source reads, as replay.mcap_out.write_raw_mcap writes offline)."""

    def __init__(self, path: str, epoch_ns: int) -> None:
        from mcap.writer import Writer

        self._epoch_ns = epoch_ns
        self._f = open(path, "wb")  # noqa: SIM115 - closed by close()
        # No chunks: every message record goes to the file as it is written (flush policy).
        self._w = Writer(self._f, use_chunking=False)
        self._w.start(profile="", library="companion-monitor")
        self._ch = self._w.register_channel(
            topic="/mavlink/raw", message_encoding="mavlink", schema_id=0
        )
        self._seq = 0

    def write(self, raw: bytes, t_ns: int) -> None:
        t = self._epoch_ns + t_ns
        self._w.add_message(self._ch, log_time=t, data=raw, publish_time=t, sequence=self._seq)
        self._seq += 1

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._w.finish()
        self._f.close()
