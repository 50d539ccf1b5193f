"""STATUSTEXT chunking round-trips through pymavlink's own parser."""

import pytest

from mavlink_io.statustext import Severity, StatusTextAssembler, StatusTextSender, chunk_statustext
from mavlink_io.wire import Encoder, PacketParser


def _round_trip(packets):
    enc = Encoder(1, 191)
    parser = PacketParser()
    raw = b"".join(enc.encode(p) for p in packets)
    return [pkt.message() for pkt in parser.feed(raw)]


@pytest.mark.parametrize(("n", "chunks"), [(49, 1), (50, 1), (51, 2), (100, 3), (200, 5)])
def test_statustext_chunk_count_and_round_trip(n, chunks):
    text = "".join(chr(ord("a") + i % 26) for i in range(n))
    packets = chunk_statustext(text, Severity.WARNING, 7)
    assert len(packets) == chunks
    received = _round_trip(packets)
    assert all(r.severity == Severity.WARNING for r in received)
    if chunks == 1:
        assert received[0].id == 0
    else:
        assert {r.id for r in received} == {7}
        assert [r.chunk_seq for r in received] == list(range(chunks))
    asm = StatusTextAssembler()
    done = [t for r in received for t in asm.feed(r, (1, 191))]
    assert done == [(Severity.WARNING, text)]


def test_last_chunk_is_nul_terminated_on_the_wire():
    packets = chunk_statustext("x" * 51, Severity.INFO, 3)
    raw = Encoder(1, 191).encode(packets[-1])
    # payload: severity (1) then 50 text bytes; the last chunk holds 'x' and then NULs
    assert b"x\x00" in raw


def test_multibyte_characters_are_never_split_between_chunks():
    text = "é" * 30  # 60 bytes
    packets = chunk_statustext(text, Severity.INFO, 1)
    for p in packets:
        p.text.decode("utf-8")
    assert b"".join(p.text for p in packets).decode() == text


def test_sender_uses_a_fresh_id_for_each_chunked_text():
    s = StatusTextSender()
    a = s.packets("a" * 60, Severity.CRITICAL)
    b = s.packets("b" * 60, Severity.CRITICAL)
    c = s.packets("short", Severity.CRITICAL)
    assert a[0].id != b[0].id and a[0].id != 0 and c[0].id == 0
