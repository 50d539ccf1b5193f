"""Log sources: tlog and MCAP (raw packets, JSON) give the same samples; damage is counted."""

from __future__ import annotations

import pytest

from replay.errors import LogFormatError
from replay.mcap_out import tlog_packets, write_raw_mcap
from replay.sources import make_source
from replay.synth import NOMINAL, synth_packets, write_tlog

PAYLOAD_BYTE = 8 + 10 + 1  # tlog stamp + MAVLink 2 header + 1: inside the payload


@pytest.fixture(scope="module")
def records():
    scenario, seed, index = NOMINAL
    return list(synth_packets(scenario, seed, index, max_s=12.0))


@pytest.fixture(scope="module")
def clean(tmp_path_factory, records):
    path = tmp_path_factory.mktemp("logs") / "clean.tlog"
    write_tlog(path, records)
    return path


def _samples(path):
    src = make_source(path)
    return list(src.samples()), src.stats()


def _tlog_bytes(records) -> list[bytes]:
    return [t.to_bytes(8, "big") + raw for t, raw in records]


def test_tlog_yields_every_sample_with_log_time_in_ns(clean, records):
    samples, st = _samples(clean)
    assert st.bad_packets == 0 and st.messages == len(records)
    assert samples[0].t_ns == records[0][0] * 1000
    assert samples[-1].t_ns == records[-1][0] * 1000
    assert all(b.t_ns >= a.t_ns for a, b in zip(samples, samples[1:], strict=False))
    kinds = {type(s).__name__ for s in samples}
    assert {"PositionFix", "Attitude", "EstimatorOutput", "VehicleState"} <= kinds


@pytest.mark.parametrize("layout", ["raw", "json"])
def test_mcap_layouts_give_the_same_samples_as_the_tlog(tmp_path, clean, layout):
    pk = list(tlog_packets(clean))
    path = tmp_path / f"{layout}.mcap"
    if layout == "raw":
        write_raw_mcap(path, ((t, b) for t, b, _ in pk))
    else:
        write_raw_mcap(path, [], ((t, m) for t, _, m in pk))
    got, st = _samples(path)
    ref, _ = _samples(clean)
    assert st.kind == "mcap" and st.bad_packets == 0
    assert got == ref


def test_mcap_with_raw_and_json_feeds_each_message_once(tmp_path, clean):
    pk = list(tlog_packets(clean))
    path = tmp_path / "both.mcap"
    write_raw_mcap(path, ((t, b) for t, b, _ in pk), ((t, m) for t, _, m in pk))
    got, _ = _samples(path)
    assert got == _samples(clean)[0]


def test_flipped_payload_bytes_are_counted_and_the_rest_kept(tmp_path, records):
    bad = {5, 40, 41, 200}
    blobs = _tlog_bytes(records)
    for i in bad:
        b = bytearray(blobs[i])
        b[PAYLOAD_BYTE] ^= 0x5A
        blobs[i] = bytes(b)
    corrupt = tmp_path / "corrupt.tlog"
    corrupt.write_bytes(b"".join(blobs))
    intact = tmp_path / "intact.tlog"
    write_tlog(intact, [r for i, r in enumerate(records) if i not in bad])
    got, st = _samples(corrupt)
    ref, _ = _samples(intact)
    assert st.bad_data == len(bad) and st.crc_errors == len(bad)
    assert st.bad_packets == len(bad)
    assert got == ref


def test_truncated_tlog_keeps_every_whole_packet_and_counts_the_cut(tmp_path, records):
    blobs = _tlog_bytes(records)
    keep = len(blobs) // 2
    path = tmp_path / "cut.tlog"
    path.write_bytes(b"".join(blobs[:keep]) + blobs[keep][:15])
    got, st = _samples(path)
    prefix = tmp_path / "prefix.tlog"
    write_tlog(prefix, records[:keep])
    assert st.truncated == 1 and st.bad_packets == 1
    assert got == _samples(prefix)[0]


def test_garbage_between_packets_is_skipped(tmp_path, records):
    blobs = _tlog_bytes(records)
    blobs.insert(30, b"\x00" * 8 + b"\x17garbage-not-mavlink\x42" * 3)
    path = tmp_path / "garbage.tlog"
    path.write_bytes(b"".join(blobs))
    got, st = _samples(path)
    assert st.bad_packets >= 1
    clean_samples = _samples_of(tmp_path, records)
    assert got == clean_samples


def _samples_of(tmp_path, records):
    p = tmp_path / "ref.tlog"
    write_tlog(p, records)
    return _samples(p)[0]


def test_backwards_timestamp_is_counted_and_its_packet_skipped(tmp_path, records):
    recs = list(records)
    t, raw = recs[50]
    recs[50] = (t - 10_000_000, raw)  # 10 s in the past: a flipped stamp byte
    path = tmp_path / "stamp.tlog"
    write_tlog(path, recs)
    got, st = _samples(path)
    assert st.bad_records == 1
    assert got == _samples_of(tmp_path, records[:50] + records[51:])


def test_truncated_mcap_yields_the_complete_chunks(tmp_path, clean):
    pk = list(tlog_packets(clean))
    full = tmp_path / "full.mcap"
    write_raw_mcap(full, ((t, b) for t, b, _ in pk), chunk_size=4096)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    got, st = _samples(cut)
    ref, _ = _samples(full)
    assert st.truncated == 1
    assert 0 < len(got) < len(ref)
    assert got == ref[: len(got)]


def _is_subsequence(small, big) -> bool:
    it = iter(big)
    return all(any(x == y for y in it) for x in small)


@pytest.mark.parametrize("where", [0.2, 1 / 3, 0.5, 0.6])
def test_corrupt_mcap_chunk_is_skipped_and_counted(tmp_path, clean, where):
    pk = list(tlog_packets(clean))
    full = tmp_path / "full.mcap"
    write_raw_mcap(full, ((t, b) for t, b, _ in pk), chunk_size=4096)
    data = bytearray(full.read_bytes())
    data[int(len(data) * where)] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    got, st = _samples(bad)
    ref, _ = _samples(full)
    assert st.bad_packets >= 1
    assert 0 < len(got) < len(ref)
    assert _is_subsequence(got, ref)


def test_bumped_chunk_crc_drops_the_chunk(tmp_path, clean):
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    pk = list(tlog_packets(clean))
    full = tmp_path / "full.mcap"
    write_raw_mcap(full, ((t, b) for t, b, _ in pk), chunk_size=4096)
    data = bytearray(full.read_bytes())
    # The second chunk's uncompressed_crc sits before its compression string and the 8-byte
    # length of its records: ... size(8) crc(4) compression(4 + n) records_len(8) records.
    seen = 0
    with open(full, "rb") as f:
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                seen += 1
                if seen == 2:
                    break
    pos = data.find(rec.data) - (4 + len(rec.compression) + 8) - 4
    assert int.from_bytes(data[pos : pos + 4], "little") == rec.uncompressed_crc
    data[pos] ^= 0x01
    bad = tmp_path / "crc.mcap"
    bad.write_bytes(bytes(data))
    got, st = _samples(bad)
    ref, _ = _samples(full)
    assert st.bad_records >= 1 and st.truncated == 0
    assert 0 < len(got) < len(ref) and _is_subsequence(got, ref)


def test_empty_file_is_one_clear_error(tmp_path):
    p = tmp_path / "empty.tlog"
    p.write_bytes(b"")
    with pytest.raises(LogFormatError, match="empty file"):
        make_source(p)


def test_foreign_file_is_one_clear_error(tmp_path):
    p = tmp_path / "notes.txt"
    p.write_text("this is not a MAVLink log\n" * 100)
    with pytest.raises(LogFormatError, match="not a MAVLink log"):
        make_source(p)


def test_foreign_file_named_tlog_fails_after_reading(tmp_path):
    p = tmp_path / "fake.tlog"
    p.write_bytes(bytes(range(256)) * 40)
    src = make_source(p)
    with pytest.raises(LogFormatError, match="no MAVLink message"):
        list(src.samples())


def test_missing_file_is_one_clear_error(tmp_path):
    with pytest.raises(LogFormatError, match="not found"):
        make_source(tmp_path / "nope.tlog")
