"""Optional MAVLink 2 signing from a key file.

The key file holds the 32-byte secret, either as 32 raw bytes or as 64 hexadecimal digits
(whitespace ignored). Signatures are 13 bytes (link id, 48-bit timestamp in 10 us units since
2015-01-01, 6 bytes of SHA-256); the receiver rejects replays per (link, system, component).
"""

from __future__ import annotations

import time
from pathlib import Path

from mavlink_io.errors import MavlinkIOError

SIGNING_KEY_LEN = 32
_EPOCH_2015 = 1420070400


class SigningKeyError(MavlinkIOError):
    """The signing key file is missing or does not hold a 32-byte key."""


def load_signing_key(path: str | Path) -> bytes:
    """Read a 32-byte signing key (raw, or 64 hex digits)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(
            f"signing key file {str(p)!r}: cannot read ({exc.strerror})"
        ) from None
    if len(data) == SIGNING_KEY_LEN:
        return data
    text = b"".join(data.split())
    if len(text) == 2 * SIGNING_KEY_LEN:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningKeyError(
        f"signing key file {str(p)!r}: expected {SIGNING_KEY_LEN} raw bytes or "
        f"{2 * SIGNING_KEY_LEN} hex digits, found {len(data)} bytes"
    )


def signing_timestamp(unix_s: float | None = None) -> int:
    """MAVLink signing timestamp (10 us units since 2015-01-01 UTC)."""
    now = time.time() if unix_s is None else unix_s
    return int(max(now - _EPOCH_2015, 0) * 100_000)


def apply_signing(codec, key: bytes, sign_outgoing: bool = True, allow_unsigned: bool = False):
    """Enable signing on a pymavlink MAVLink object (private to mavlink_io).

    ``allow_unsigned`` accepts unsigned incoming packets too (e.g. during a migration).
    """
    if len(key) != SIGNING_KEY_LEN:
        raise SigningKeyError(f"signing key: expected {SIGNING_KEY_LEN} bytes, found {len(key)}")
    s = codec.signing
    s.secret_key = bytes(key)
    s.sign_outgoing = sign_outgoing
    s.allow_unsigned_callback = (lambda _mav, _msgid: True) if allow_unsigned else None
    s.link_id = 1
    s.timestamp = signing_timestamp()


def sign_encoder(encoder, key: bytes) -> None:
    """Sign everything a :class:`mavlink_io.wire.Encoder` encodes from now on with ``key``.

    For senders that encode once and write the same bytes on several links (the emulator).
    """
    apply_signing(encoder._codec, key, sign_outgoing=True)
