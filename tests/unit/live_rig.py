"""Test rig for the live loop on an injected clock: ``companion.app.LiveMonitor`` stepped by
hand against a scripted autopilot of hand-made packets over an in-process link.

Not a test module. The scripted autopilot is far cheaper than the emulator's world (an hour
of taxiing in seconds), so tests of what the monitor sends over long stretches use it; tests
of closed-loop behaviour use harness/loopback.py (the emulator).

The script: an aircraft taxis down KMWH 04 along the centreline with a gentle lateral sway
(|cte| <= ``sway_m``), ``run_s`` per taxi run then ``rest_s`` standing still, over and over;
HEARTBEAT 1 Hz, GLOBAL_POSITION_INT and ATTITUDE 10 Hz (or 10 / ``pos_every``), GPS_RAW_INT 5 Hz, SYSTEM_TIME 1 Hz,
the estimator (NAMED_VALUE_FLOAT ACT_CTE/ACT_HE) 1 Hz, and a ground station's HEARTBEAT
(system 255, component 190) forwarded at 1 Hz, as ArduPilot does. ``dead_reckon_s``: for the
first seconds positions are dead-reckoned near 0 N 0 E with GPS fix_type 0 (ArduPilot before
its first fix, as recorded from SITL). It answers COMMAND_LONG with ACCEPTED and records every
STATUSTEXT the companion sends (what every ground station then shows).
"""

from __future__ import annotations

import dataclasses
import math

from companion.app import LiveMonitor, LiveOptions, load_forecasters
from companion.config import default_config
from geometry import KMWH_04
from mavlink_io import messages as m
from mavlink_io.memlink import memory_pair
from mavlink_io.statustext import StatusTextAssembler
from mavlink_io.wire import Encoder

STEP_NS = 100_000_000  # one script step: the 10 Hz telemetry period
_UTC0_US = 1_750_000_000_000_000


class SimClock:
    def __init__(self) -> None:
        self.t_ns = 1_000_000_000

    def __call__(self) -> int:
        return self.t_ns


def rig_config(**mavlink):
    """The default config with the rover profile (HOLD) and ``mavlink`` overrides."""
    from companion.config import DEFAULT_ACTION, ActionConfig
    from mavlink_io.profiles import AutopilotProfile

    cfg = default_config()
    rover = AutopilotProfile.ARDUPILOT_ROVER
    # The forecast deadline is measured on the machine's clock: a loaded CI machine must not
    # turn it into a health alert in a test about the link.
    health = dataclasses.replace(cfg.health, forecaster_deadline_ms=60_000.0)
    cfg = dataclasses.replace(cfg, action=ActionConfig(rover, DEFAULT_ACTION[rover]), health=health)
    if mavlink:
        cfg = dataclasses.replace(cfg, mavlink=dataclasses.replace(cfg.mavlink, **mavlink))
    return cfg


class ScriptedAutopilot:
    """The other end of the companion's link (module docstring). ``system`` its id."""

    def __init__(
        self,
        link,
        system: int = 1,
        run_s: float = 200.0,
        rest_s: float = 20.0,
        speed_mps: float = 8.0,
        sway_m: float = 0.8,
        dead_reckon_s: float = 0.0,
        gcs: bool = True,
        pos_every: int = 1,
    ) -> None:
        self.link = link
        self.enc = Encoder(system, 1)
        self.gcs_enc = Encoder(255, 190)
        self.system = system
        self.run_s, self.rest_s, self.speed, self.sway = run_s, rest_s, speed_mps, sway_m
        self.dead_reckon_s = dead_reckon_s
        self.gcs = gcs
        self.pos_every = pos_every  # position and attitude every this many steps (1: 10 Hz)
        self.k = 0  # script steps (100 ms) since start
        self.boot_k = 0  # step of the last boot (time_boot_ms origin)
        self.silent = False  # nothing sent (a dead link), what arrives is lost
        self.texts: list[tuple[float, int, str, tuple[int, int]]] = []
        self.commands: list[tuple[float, m.CommandLong]] = []
        self.stream_requests = 0
        self._asm = StatusTextAssembler()
        self._wire: dict[tuple[int, int], tuple[int, int]] = {}  # -> (lat, lon) degE7

    @property
    def t_s(self) -> float:
        return self.k * STEP_NS / 1e9

    def _state(self, t: float) -> tuple[float, float, float]:
        """(along m, cte m, speed m/s) at script time ``t``."""
        period = self.run_s + self.rest_s
        tr = t % period
        moving = tr < self.run_s
        along = self.speed * min(tr, self.run_s)
        cte = self.sway * math.sin(2 * math.pi * t / 40.0)
        return along, cte, self.speed if moving else 0.0

    def _send(self, msg, enc=None) -> None:
        if not self.silent:
            self.link.send_raw((enc or self.enc).encode(msg))

    def step(self) -> None:
        """One 100 ms step: what is due is sent, what arrived is read."""
        self.k += 1
        k, t = self.k, self.t_s
        boot_ms = (k - self.boot_k) * 100
        rw = KMWH_04
        along, cte, v = self._state(t)
        dr = t < self.dead_reckon_s
        if k % 10 == 0:
            self._send(m.Heartbeat(10, 3, 129, 10, 4))  # ground rover, ArduPilot, armed, AUTO
            self._send(m.SystemTimeMsg(_UTC0_US + int(t * 1e6), boot_ms))
            if self.gcs:
                self._send(m.Heartbeat(6, 8, 0, 0, 4), self.gcs_enc)
        if k % 2 == 0:
            fix = 0 if dr else 3
            self._send(m.GpsRawInt(int(t * 1e6), fix, 0, 0, 0, 80, 120, 0, 0, 0 if dr else 14))
        if k % self.pos_every:
            self._finish_step(k, boot_ms, cte)
            return
        # 10 Hz (/ pos_every): position and attitude
        if dr:
            la, lo = 2300 + k, 2000 + k
        else:  # the script repeats (run period, sway period): the geodesy once per position
            key = (k % int(round((self.run_s + self.rest_s) * 10)), k % 400)
            if key not in self._wire:
                lat, lon = rw.from_runway(along, cte)
                self._wire[key] = int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7))
            la, lo = self._wire[key]
        hdg = rw.heading_rad
        vn, ve = v * math.cos(hdg), v * math.sin(hdg)
        cd = int(round(math.degrees(hdg) * 100)) % 36000
        self._send(
            m.GlobalPositionInt(boot_ms, la, lo, 360000, 0, int(vn * 100), int(ve * 100), 0, cd)
        )
        self._send(m.AttitudeMsg(boot_ms, 0.0, 0.0, math.remainder(hdg, 2 * math.pi)))
        self._finish_step(k, boot_ms, cte)

    def _finish_step(self, k: int, boot_ms: int, cte: float) -> None:
        if k % 10 == 5:
            self._send(m.NamedValueFloat(boot_ms, "ACT_CTE", cte + 0.1))
            self._send(m.NamedValueFloat(boot_ms, "ACT_HE", 0.2))
        self._read()

    def _read(self) -> None:
        for pkt in self.link.recv():
            if self.silent:
                continue
            msg = pkt.message()
            if isinstance(msg, m.StatusText):
                src = (pkt.src_system, pkt.src_component)
                for sev, text in self._asm.feed(msg, src):
                    self.texts.append((self.t_s, int(sev), text, src))
            elif isinstance(msg, m.CommandLong):
                if msg.command in (511,):
                    self.stream_requests += 1
                else:
                    self.commands.append((self.t_s, msg))
                if msg.target_system == self.system:
                    self._send(m.CommandAck(msg.command, 0, pkt.src_system, pkt.src_component))
            elif isinstance(msg, m.RequestDataStream):
                self.stream_requests += 1

    def reboot(self) -> None:
        """time_boot_ms and the sequence numbers start again."""
        self.boot_k = self.k
        self.enc = Encoder(self.system, 1)


class Rig:
    """A LiveMonitor (test forecaster) and a ScriptedAutopilot on one link and one clock."""

    def __init__(self, cfg=None, options: LiveOptions | None = None, **script) -> None:
        self.cfg = cfg or rig_config()
        self.clock = SimClock()
        self.mon_link, ap_link = memory_pair("mem:companion", "mem:autopilot", (1, 191), (1, 1))
        self.ap = ScriptedAutopilot(ap_link, **script)
        self.events: list[tuple[float, str, str]] = []
        fc, _ = load_forecasters(self.cfg, test_forecaster=True)
        self.opens = 0
        self.monitor = LiveMonitor(
            self.cfg,
            fc,
            options or LiveOptions(conn="mem:companion"),
            on_event=lambda t, k, d: self.events.append((t / 1e9, k, d)),
            wall_ns=self.clock,
            link_factory=self._open,
            sleep=lambda _s: None,
        )
        self.monitor.start()

    def _open(self, conn, system, component):
        self.opens += 1
        return self.mon_link

    def run_for(self, sim_s: float, every: int = 1) -> None:
        """``sim_s`` of script time; the monitor steps every ``every`` script steps."""
        for i in range(int(round(sim_s * 1e9 / STEP_NS))):
            self.ap.step()
            self.clock.t_ns += STEP_NS
            if i % every == every - 1:
                self.monitor.step()

    def kinds(self, *kinds: str) -> list[tuple[float, str, str]]:
        return [e for e in self.events if e[1] in kinds]

    def close(self):
        self.monitor.stop("test")
        try:
            return self.monitor.summary()
        finally:
            self.monitor.close()
