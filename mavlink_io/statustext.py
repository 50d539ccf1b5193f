"""STATUSTEXT with a severity, chunked beyond 50 bytes, and reassembled on the other side.

Chunking (MAVLink common.xml): a text of at most 50 bytes is one packet with id 0. Longer texts
share one non-zero ``id`` and number their packets ``chunk_seq`` 0, 1, ...; a NUL in a chunk
marks the last one, so a text that fills its last chunk exactly gets one more, empty chunk.
pymavlink pads short text with NULs, which is the terminator. Texts are UTF-8; a chunk never
splits a character.
"""

from __future__ import annotations

from enum import IntEnum

from mavlink_io.messages import STATUSTEXT_LEN, StatusText


class Severity(IntEnum):
    """MAV_SEVERITY."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


def _split_utf8(text: str, size: int) -> list[bytes]:
    chunks: list[bytes] = []
    cur = b""
    for ch in text:
        b = ch.encode("utf-8")
        if len(cur) + len(b) > size:
            chunks.append(cur)
            cur = b""
        cur += b
    chunks.append(cur)
    return chunks


def chunk_statustext(text: str, severity: Severity, text_id: int) -> tuple[StatusText, ...]:
    """Split ``text`` into STATUSTEXT packets. ``text_id`` (1..65535) is used only when more
    than one packet is needed."""
    data = text.encode("utf-8")
    if len(data) <= STATUSTEXT_LEN:
        return (StatusText(int(severity), data, 0, 0),)
    if not 1 <= text_id <= 65535:
        raise ValueError(f"text_id={text_id}: expected 1..65535 for a chunked STATUSTEXT")
    parts = _split_utf8(text, STATUSTEXT_LEN)
    if len(parts[-1]) == STATUSTEXT_LEN:
        parts.append(b"")  # the terminating NUL needs a chunk of its own
    return tuple(StatusText(int(severity), p, text_id, i) for i, p in enumerate(parts))


class StatusTextSender:
    """Hands out chunk ids 1..65535 in turn so consecutive long texts never share one."""

    def __init__(self) -> None:
        self._next_id = 1

    def packets(self, text: str, severity: Severity) -> tuple[StatusText, ...]:
        out = chunk_statustext(text, severity, self._next_id)
        if len(out) > 1:
            self._next_id = self._next_id % 65535 + 1
        return out


class StatusTextAssembler:
    """Receiver side: STATUSTEXT packets (per source) -> complete texts.

    ``feed`` returns (severity, text) when a text is complete. A text whose chunks stop
    arriving is emitted as far as it got when the next text from that source starts.
    """

    def __init__(self) -> None:
        self._parts: dict[tuple[int, int, int], tuple[int, dict[int, bytes]]] = {}

    def feed(self, st: StatusText, src: tuple[int, int] = (0, 0)) -> list[tuple[Severity, str]]:
        done: list[tuple[Severity, str]] = []
        if st.id == 0:
            done.append(
                (Severity(st.severity), st.text.split(b"\0", 1)[0].decode("utf-8", "replace"))
            )
            return done
        key = (src[0], src[1], st.id)
        for other in [k for k in self._parts if k[:2] == key[:2] and k != key]:
            done.append(self._emit(other))
        sev, chunks = self._parts.setdefault(key, (st.severity, {}))
        chunks[st.chunk_seq] = st.text
        if len(st.text.split(b"\0", 1)[0]) < STATUSTEXT_LEN:
            done.append(self._emit(key))
        return done

    def _emit(self, key) -> tuple[Severity, str]:
        sev, chunks = self._parts.pop(key)
        data = b"".join(chunks[i].split(b"\0", 1)[0] for i in sorted(chunks))
        return Severity(sev), data.decode("utf-8", "replace")
