"""What bench.fuzz sends: a valid autopilot's stream and the fuzz (random, mutated and
absurd packets), drawn from a seeded generator. Kept apart from the benchmark's loop."""

from __future__ import annotations

import math
import struct

import numpy as np


class Autopilot:
    """The valid stream: what a taxiing rover's autopilot sends, paced on the wall clock."""

    def __init__(self) -> None:
        from geometry import KMWH_04
        from mavlink_io.wire import Encoder

        self.enc = Encoder(1, 1)
        self.rw = KMWH_04
        self.k = 0

    def due(self, t_s: float) -> list[bytes]:
        from mavlink_io import messages as m

        out = []
        while self.k <= t_s * 10:
            k, t = self.k, self.k / 10
            self.k += 1
            boot = 60000 + 100 * k
            lat, lon = self.rw.from_runway(2.0 * (t % 900.0), 0.3 * math.sin(t / 7))
            la, lo = int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7))
            hdg = self.rw.heading_rad
            out.append(
                self.enc.encode(m.GlobalPositionInt(boot, la, lo, 360000, 0, 150, 110, 0, 5370))
            )
            out.append(
                self.enc.encode(m.AttitudeMsg(boot, 0.0, 0.0, math.remainder(hdg, 2 * math.pi)))
            )
            if k % 2 == 0:
                out.append(
                    self.enc.encode(m.GpsRawInt(int(t * 1e6), 3, la, lo, 0, 80, 120, 186, 5370, 14))
                )
            if k % 10 == 0:
                out.append(self.enc.encode(m.Heartbeat(10, 3, 129, 10, 4)))
                out.append(
                    self.enc.encode(m.SystemTimeMsg(1_750_000_000_000_000 + int(t * 1e6), boot))
                )
            if k % 10 == 5:
                out.append(self.enc.encode(m.NamedValueFloat(boot, "ACT_CTE", 0.2)))
                out.append(self.enc.encode(m.NamedValueFloat(boot, "ACT_HE", 0.1)))
        return out


class Fuzzer:
    """Draws one fuzz packet at a time (module docstring), seeded."""

    def __init__(self, seed: int, valid: Autopilot) -> None:
        from mavlink_io._mav import mavlink

        self.rng = np.random.default_rng([seed, 0xF022])
        self.mav = mavlink
        self.ids = sorted(mavlink.mavlink_map)
        self.valid = valid
        self.samples = valid.due(2.0)  # valid packets to mutate
        self.seq = 0
        self.counts: dict[str, int] = {}

    def _frame(self, msgid: int, payload: bytes, sysid: int, compid: int) -> bytes:
        cls = self.mav.mavlink_map[msgid]
        hdr = struct.pack(
            "<BBBBBBBHB", 0xFD, len(payload), 0, 0, self.seq % 256, sysid, compid,
            msgid & 0xFFFF, msgid >> 16,
        )  # fmt: skip
        self.seq += 1
        crc = self.mav.x25crc(hdr[1:] + payload)
        crc.accumulate(struct.pack("B", cls.crc_extra))
        return hdr + payload + struct.pack("<H", crc.crc)

    def _random_message(self) -> bytes:
        r = self.rng
        msgid = int(self.ids[int(r.integers(len(self.ids)))])
        size = self.mav.mavlink_map[msgid].unpacker.size  # payload bytes (may be truncated)
        n = int(r.integers(1, max(1, size) + 1))
        payload = r.integers(0, 256, n, dtype=np.uint8).tobytes()
        sysid = 1 if r.random() < 0.5 else int(r.integers(0, 256))
        return self._frame(msgid, payload, sysid, int(r.integers(0, 256)))

    def _absurd(self) -> bytes:
        from mavlink_io import messages as m
        from mavlink_io.wire import Encoder

        r = self.rng
        enc = Encoder(1, 1)
        nan, inf = float("nan"), float("inf")
        big = [0, 2**31 - 1, -(2**31), 900_000_000, -900_000_000][int(r.integers(5))]
        choice = int(r.integers(6))
        if choice == 0:
            msg = m.GlobalPositionInt(
                int(r.integers(0, 2**32)),
                big,
                big,
                big,
                0,
                32767,
                -32768,
                0,
                int(r.integers(0, 65536)),
            )
        elif choice == 1:
            msg = m.AttitudeMsg(
                int(r.integers(0, 2**32)), nan, inf, float(r.choice([nan, inf, -inf, 1e30]))
            )
        elif choice == 2:
            msg = m.NamedValueFloat(
                int(r.integers(0, 2**32)),
                str(r.choice(["ACT_CTE", "ACT_HE"])),
                float(r.choice([nan, inf, -inf, 1e38])),
            )
        elif choice == 3:
            msg = m.GpsRawInt(
                int(r.integers(0, 2**63)),
                int(r.integers(0, 256)),
                big,
                big,
                0,
                65535,
                65535,
                65535,
                65535,
                255,
            )
        elif choice == 4:
            usec = [0, 1, 2**63, 2**64 - 1][int(r.integers(4))]
            msg = m.SystemTimeMsg(usec, int(r.integers(0, 2**32)))
        else:
            msg = m.VfrHud(nan, inf, int(r.integers(-32768, 32768)), 0, nan)
        return enc.encode(msg)

    def _identity(self) -> bytes:
        from mavlink_io import messages as m
        from mavlink_io.wire import Encoder

        r = self.rng
        sysid = 1 if r.random() < 0.2 else int(r.integers(1, 256))
        enc = Encoder(sysid, int(r.integers(0, 256)))
        return enc.encode(
            m.Heartbeat(
                int(r.integers(0, 256)),
                int(r.integers(0, 256)),
                int(r.integers(0, 256)),
                int(r.integers(0, 2**32)),
                int(r.integers(0, 256)),
            )
        )

    def _at_us(self) -> bytes:
        from mavlink_io import messages as m
        from mavlink_io.wire import Encoder

        r = self.rng
        enc = Encoder(1 if r.random() < 0.5 else int(r.integers(1, 256)), int(r.integers(0, 256)))
        c = int(r.integers(3))
        if c == 0:
            params = tuple(float(x) for x in r.normal(0, 1e6, 7))
            msg = m.CommandLong(1, 191, int(r.integers(0, 65536)), int(r.integers(0, 256)), params)
        elif c == 1:
            msg = m.CommandAck(
                int(r.choice([176, 400, 511, int(r.integers(0, 65536))])),
                int(r.integers(0, 256)),
                1,
                191,
            )
        else:
            msg = m.StatusText(
                int(r.integers(0, 256)), bytes(r.integers(0, 256, 50, dtype=np.uint8))
            )
        return enc.encode(msg)

    def _mutated(self) -> bytes:
        r = self.rng
        raw = bytearray(self.samples[int(r.integers(len(self.samples)))])
        c = int(r.integers(5))
        if c == 0:
            for _ in range(int(r.integers(1, 4))):
                i = int(r.integers(len(raw)))
                raw[i] ^= 1 << int(r.integers(8))
        elif c == 1:
            raw = raw[: int(r.integers(1, len(raw)))]
        elif c == 2:
            raw = raw + self.samples[int(r.integers(len(self.samples)))][: int(r.integers(1, 20))]
        elif c == 3:
            raw[1] = int(r.integers(0, 256))  # length
        else:
            raw[-1] ^= 0xFF  # CRC
        return bytes(raw)

    def next(self) -> bytes:
        r = self.rng
        x = r.random()
        if x < 0.15:
            kind, data = (
                "random_bytes",
                r.integers(0, 256, int(r.integers(1, 301)), dtype=np.uint8).tobytes(),
            )
        elif x < 0.2:
            n = int(r.integers(0, 256))
            kind, data = (
                "mavlink1_random",
                bytes([0xFE, n]) + r.integers(0, 256, n + 6, dtype=np.uint8).tobytes(),
            )
        elif x < 0.45:
            kind, data = "mutated", self._mutated()
        elif x < 0.75:
            kind, data = "random_message", self._random_message()
        elif x < 0.85:
            kind, data = "absurd_telemetry", self._absurd()
        elif x < 0.93:
            kind, data = "heartbeat_identity", self._identity()
        else:
            kind, data = "aimed_at_companion", self._at_us()
        self.counts[kind] = self.counts.get(kind, 0) + 1
        return data
