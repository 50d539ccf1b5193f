"""The one place pymavlink is imported: MAVLink 2, ardupilotmega dialect, no globals leaking.

pymavlink chooses MAVLink 1 or 2 from the ``MAVLINK20`` environment variable at import and at
``set_dialect`` time, and its ``mavutil`` keeps the dialect in a module global. We set the
variable before importing and name the dialect explicitly, so whichever room imports
mavlink_io first gets the same wire protocol. Other modules of this room import ``mavlink``
(the generated dialect module) and ``mavutil`` from here; nothing outside mavlink_io/ should.
"""

from __future__ import annotations

import io
import os
import sys
import types

DIALECT = "ardupilotmega"
# Must precede the first pymavlink import anywhere in the process (MAVLINK.md). mavutil loads
# the dialect MAVLINK_DIALECT names when it is imported, by default "all" (every dialect,
# ~0.3 s and ~10 MB more at start-up); ours is ardupilotmega.
os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", DIALECT)


class _NotLoaded(types.ModuleType):
    def __getattr__(self, name: str):
        raise ImportError("pymavlink's 'all' MAVLink 1 dialect is not loaded (mavlink_io/_mav.py)")


# mavutil also imports the MAVLink 1 "all" dialect unconditionally, only so that PyInstaller
# finds it (~50 ms and 4 MB at every start-up); we never use it: a placeholder stands in.
if "pymavlink.dialects.v10.all" not in sys.modules:
    sys.modules["pymavlink.dialects.v10.all"] = _NotLoaded("pymavlink.dialects.v10.all")

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

mavutil.set_dialect(DIALECT)

# Messages with these ids are pymavlink's own markers, not wire messages.
BAD_DATA_ID = mavlink.MAVLINK_MSG_ID_BAD_DATA
UNKNOWN_ID = mavlink.MAVLINK_MSG_ID_UNKNOWN


class _Sink(io.RawIOBase):
    """A write-only file that keeps the last packet: lets us use MAVLink.send() to encode."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []

    def writable(self) -> bool:
        return True

    def write(self, b) -> int:  # type: ignore[override]
        self.chunks.append(bytes(b))
        return len(b)


def new_codec(source_system: int, source_component: int) -> mavlink.MAVLink:
    """A MAVLink 2 encoder/parser with no link behind it (encoding and byte-stream parsing).

    ``robust_parsing`` is on, so corrupt input comes back as BAD_DATA messages, never raises.
    """
    m = mavlink.MAVLink(_Sink(), srcSystem=source_system, srcComponent=source_component)
    m.robust_parsing = True
    return m


def encode(codec: mavlink.MAVLink, msg) -> bytes:
    """Pack one message with ``codec``'s identity, sequence and signing; returns the bytes."""
    buf = msg.pack(codec)
    codec.seq = (codec.seq + 1) % 256
    codec.total_packets_sent += 1
    codec.total_bytes_sent += len(buf)
    return bytes(buf)
