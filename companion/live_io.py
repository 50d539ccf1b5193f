"""I/O helpers of the live driver (companion/app.py): recording of the link's traffic with
the driver clock's time, and the HEARTBEAT test for "is this a vehicle"."""

from __future__ import annotations

from collections.abc import Callable

# HEARTBEAT types that are never the vehicle's autopilot (GCS, onboard computer, gimbal, ADS-B,
# camera) and MAV_AUTOPILOT_INVALID: the same rule as mavlink_io.decode uses to learn it.
_NOT_VEHICLE_TYPES = frozenset({6, 18, 26, 27, 30})
_MAV_AUTOPILOT_INVALID = 8


def is_vehicle(pkt) -> bool:
    f = pkt.fields()
    return f.get("type") not in _NOT_VEHICLE_TYPES and f.get("autopilot") != _MAV_AUTOPILOT_INVALID


class RecordingLink:
    """A MavlinkLink whose traffic goes to the recorders with the driver clock's time: sent
    packets when sent, received ones by the loop with the time their samples got."""

    def __init__(self, link, recorders: list, clock_ns: Callable[[], int]) -> None:
        self._link = link
        self._recorders = recorders
        self._clock_ns = clock_ns

    def send(self, msg) -> bytes:
        raw = self._link.send(msg)
        if self._recorders:
            t = self._clock_ns()
            for r in self._recorders:
                r.write(raw, t)
        return raw

    def record_received(self, pkts, t_ns: int) -> None:
        for r in self._recorders:
            for pkt in pkts:
                if not pkt.bad:
                    r.write(pkt.raw, t_ns)

    def __getattr__(self, name):
        return getattr(self._link, name)


class TlogRecorder:
    """mavlink_io's TlogWriter stamped with Unix time at start + driver clock (us)."""

    def __init__(self, writer, epoch_ns: int) -> None:
        self._w = writer
        self._epoch_ns = epoch_ns

    def write(self, raw: bytes, t_ns: int) -> None:
        self._w.write(raw, (self._epoch_ns + t_ns) // 1000)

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
        self._w = Writer(self._f)
        self._w.start(profile="", library="companion-monitor")
        self._ch = self._w.register_channel(
            topic="/mavlink/raw", message_encoding="mavlink", schema_id=0
        )
        self._seq = 0

    def write(self, raw: bytes, t_ns: int) -> None:
        t = self._epoch_ns + t_ns
        self._w.add_message(self._ch, log_time=t, data=raw, publish_time=t, sequence=self._seq)
        self._seq += 1

    def close(self) -> None:
        self._w.finish()
        self._f.close()
