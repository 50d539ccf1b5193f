"""The live monitor and the autopilot emulator in one process, on one simulated clock.

The monitor is ``companion.app.LiveMonitor``, the live loop itself, stepped one iteration per
world step (50 ms simulated) with its wall clock injected; the emulator is
``sim.emulator.Emulator``; between them in-process links (mavlink_io/memlink.py) carry MAVLink
2 bytes through the same parsers as sockets. A ground station on the emulator's second link
sends a HEARTBEAT at 1 Hz, as QGroundControl and Mission Planner do (the emulator forwards it
to the companion, as ArduPilot does), and keeps every STATUSTEXT it hears: what a pilot sees.
Hours of simulated taxiing take minutes: tests of link faults and ``bench.soak`` use it.

    lb = Loopback(cfg, forecasters, EmulatorConfig(seed=89, profile=ROVER))
    lb.run_for(60.0)
    summary = lb.close()           # the monitor's LiveSummary
    lb.gcs.texts                   # [(t_s, (system, component), severity, text), ...]

Link faults a test injects: ``monitor_link.down = True`` (no bytes either way),
``unplug()`` / ``replug()`` (the monitor's link fails, reopening fails until replugged),
``inject(raw)`` (bytes from another system on the same link), the emulator's own faults
(``FaultConfig``: link losses, reboots, GPS dropouts, packet loss, garbage, ...).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import IO

from companion.app import LiveMonitor, LiveOptions, LiveSummary
from companion.config import MonitorConfig
from companion.decisions import Requirement
from mavlink_io.errors import MavlinkIOError
from mavlink_io.memlink import MemoryLink, memory_pair
from models.api import Forecaster
from sim.emulator import Emulator
from sim.emulator_config import EmulatorConfig

MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE = 6, 8, 4


class SimClock:
    """A wall clock that moves only when told (int ns)."""

    def __init__(self, t_ns: int = 1_000_000_000) -> None:
        self.t_ns = t_ns

    def __call__(self) -> int:
        return self.t_ns

    def advance(self, dt_ns: int) -> None:
        self.t_ns += dt_ns


class GroundStation:
    """A GCS on ``link``: HEARTBEAT every ``period_s`` (system 255, component 190, type GCS)
    and every STATUSTEXT it hears, reassembled, with the simulated time it arrived."""

    def __init__(self, link: MemoryLink, period_s: float = 1.0) -> None:
        from mavlink_io.statustext import StatusTextAssembler

        self.link = link
        self.period_s = period_s
        self._next = 0.0
        self._asm = StatusTextAssembler()
        self.texts: list[tuple[float, tuple[int, int], int, str]] = []
        self.heartbeats_sent = 0

    def step(self, t_s: float) -> None:
        from mavlink_io.messages import Heartbeat, StatusText

        if t_s >= self._next:
            self._next = t_s + self.period_s
            self.link.send(Heartbeat(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE))
            self.heartbeats_sent += 1
        for pkt in self.link.recv():
            msg = pkt.message()
            if isinstance(msg, StatusText):
                src = (pkt.src_system, pkt.src_component)
                for sev, text in self._asm.feed(msg, src):
                    self.texts.append((t_s, src, int(sev), text))

    def texts_from(self, src: tuple[int, int]) -> list[tuple[float, int, str]]:
        return [(t, sev, text) for t, s, sev, text in self.texts if s == src]


class Loopback:
    """Emulator + LiveMonitor (+ a ground station) in one thread (module docstring)."""

    def __init__(
        self,
        config: MonitorConfig,
        forecasters: Mapping[Requirement, Forecaster],
        emulator_config: EmulatorConfig,
        options: LiveOptions | None = None,
        gcs: bool = True,
        log_stream: IO[str] | None = None,
        on_event: Callable[[int, str, str], None] | None = None,
        on_cycle=None,
    ) -> None:
        self.clock = SimClock()
        ec = emulator_config
        ap_ident, mon_ident = (ec.system_id, ec.component_id), (1, config.mavlink.component_id)
        self.monitor_link, ap_end = memory_pair(
            "mem:companion", "mem:autopilot", mon_ident, ap_ident
        )
        gcs_end = self.gcs = None
        if gcs:
            ap_gcs, gcs_end = memory_pair("mem:autopilot-gcs", "mem:gcs", ap_ident, (255, 190))
            self.gcs = GroundStation(gcs_end)
        ends = {"mem:autopilot": ap_end, "mem:gcs": ap_gcs if gcs else None}

        def emulator_link(conn, system, component, recorder=None):
            end = ends[conn]
            end.recorder = recorder
            return end

        self.emulator = Emulator(
            "mem:autopilot", ec, gcs=("mem:gcs",) if gcs else (), link_factory=emulator_link
        )
        self.dt_ns = int(round(self.emulator.world.config.dt_s * 1e9))
        self.unplugged = False
        self.link_opens = 0
        opts = options or LiveOptions(conn="mem:companion")
        self.monitor = LiveMonitor(
            config,
            forecasters,
            opts,
            log_stream,
            on_cycle=on_cycle,
            on_event=on_event,
            wall_ns=self.clock,
            link_factory=self._open_monitor_link,
            sleep=lambda _s: None,
        )
        self.monitor.start()

    # -- the monitor's link -------------------------------------------------------------------
    def _open_monitor_link(self, conn: str, system: int, component: int) -> MemoryLink:
        self.link_opens += 1
        if self.link_opens == 1:
            return self.monitor_link
        if self.unplugged:
            raise MavlinkIOError(f"cannot open MAVLink link {conn}: no such device")
        ec = self.emulator.config
        self.monitor_link, ap_end = memory_pair(
            conn, "mem:autopilot", (system, component), (ec.system_id, ec.component_id)
        )
        self.emulator.links[0] = ap_end
        return self.monitor_link

    def unplug(self) -> None:
        """The monitor's link fails (a serial adapter pulled): its next read raises, and
        reopening fails until :meth:`replug`."""
        self.unplugged = True
        self.monitor_link.fail_with("device disconnected")

    def replug(self) -> None:
        self.unplugged = False

    def inject(self, raw: bytes) -> None:
        """Bytes from another system on the companion's link (another vehicle, a forger)."""
        self.monitor_link._inbox.append(bytes(raw))

    # -- running ------------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self.emulator.t_s

    def step(self) -> None:
        """One world step: the emulator, then the monitor, then the ground station."""
        self.emulator.step()
        self.clock.advance(self.dt_ns)
        self.monitor.step()
        if self.gcs is not None:
            self.gcs.step(self.t_s)

    def run_for(self, sim_s: float, until: Callable[[], bool] | None = None) -> bool:
        """Step ``sim_s`` simulated seconds (or until ``until()``); True when ``until`` held."""
        end = self.t_s + sim_s
        while self.t_s < end - 1e-9:
            self.step()
            if until is not None and until():
                return True
        return False

    def next_run(self, scenario, seed: int, faults=None, continue_lateral: bool = True) -> None:
        """Another taxi run on the same autopilot (sim.emulator.Emulator.next_run). With
        ``continue_lateral`` it starts at the cte and he the last one ended with, so the
        aircraft does not jump sideways between runs (it turned around on the runway)."""
        import dataclasses

        w = self.emulator.world
        if continue_lateral:
            scenario = dataclasses.replace(
                scenario, start_cte_m=float(w.cte_m[0]), start_he_rad=float(w.he_rad[0])
            )
        self.emulator.next_run(scenario, seed, faults)

    def rest(self, seconds: float) -> None:
        """The aircraft brakes to a stop and stands for ``seconds`` (between taxi runs)."""
        self.emulator.world.brake[0] = True
        self.run_for(seconds)

    def run_taxi(self, max_s: float = 600.0) -> None:
        """Step until the emulator's current taxi run has finished (or ``max_s``)."""
        end = self.t_s + max_s
        while not self.emulator.finished and self.t_s < end:
            self.step()

    def close(self) -> LiveSummary:
        """End the monitor's run; its summary."""
        mon = self.monitor
        mon.stop("loopback closed")
        try:
            return mon.summary()
        finally:
            mon.close()
            self.emulator.close()
