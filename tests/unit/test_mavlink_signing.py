"""Signing key files: size errors are clear; a signed packet verifies with the same key only."""

import pytest

from mavlink_io._mav import encode, new_codec
from mavlink_io.messages import Heartbeat
from mavlink_io.signing import SigningKeyError, apply_signing, load_signing_key
from mavlink_io.wire import packet_from_pymavlink, to_pymavlink


def test_raw_and_hex_key_files_load(tmp_path):
    key = bytes(range(32))
    (tmp_path / "raw.key").write_bytes(key)
    (tmp_path / "hex.key").write_text(key.hex() + "\n")
    assert load_signing_key(tmp_path / "raw.key") == key
    assert load_signing_key(tmp_path / "hex.key") == key


@pytest.mark.parametrize("size", [0, 16, 31, 33, 64])
def test_wrong_size_key_file_is_rejected_with_size(tmp_path, size):
    p = tmp_path / "bad.key"
    p.write_bytes(b"\x01" * size)
    with pytest.raises(SigningKeyError, match=f"found {size} bytes"):
        load_signing_key(p)


def test_missing_key_file_names_the_path(tmp_path):
    with pytest.raises(SigningKeyError, match="nope.key"):
        load_signing_key(tmp_path / "nope.key")


def _signed_heartbeat(key):
    tx = new_codec(1, 191)
    apply_signing(tx, key)
    return encode(tx, to_pymavlink(Heartbeat(18, 8)))


def test_signed_packet_accepted_with_same_key_and_rejected_with_another():
    key = bytes(range(32))
    raw = _signed_heartbeat(key)
    assert len(raw) == 12 + 9 + 13  # header+crc, heartbeat payload, signature
    good = new_codec(1, 1)
    apply_signing(good, key, sign_outgoing=False)
    (pkt,) = [packet_from_pymavlink(p) for p in good.parse_buffer(raw)]
    assert not pkt.bad and pkt.name == "HEARTBEAT"
    bad = new_codec(1, 1)
    apply_signing(bad, bytes(32), sign_outgoing=False)
    (pkt,) = [packet_from_pymavlink(p) for p in bad.parse_buffer(raw)]
    assert pkt.bad and "signature" in pkt.reason.lower()
