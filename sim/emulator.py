"""A SITL-style autopilot emulator: TaxiWorld (N = 1) speaking MAVLink 2 like ArduPilot.

`companion sim --conn udpout:127.0.0.1:14550 --seed S [--profile ...] [--speedup X]
[--record out.tlog] [--signing-key FILE]` or, programmatically, ``Emulator(conn, EmulatorConfig(...))`` with
``step()`` / ``run_for(sim_s)`` / ``run()`` and ``stop()``.

As the autopilot (system 1, component 1) it sends HEARTBEAT (type and custom_mode per profile,
armed flag) at 1 Hz, GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD, GPS_RAW_INT, SYSTEM_TIME and
EKF_STATUS_REPORT at 2-10 Hz (changed by SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM; ArduPilot
streams 1 Hz until asked: docs/SITL.md), and the
estimator's outputs as NAMED_VALUE_FLOAT at the control rate. It answers COMMAND_LONG with
COMMAND_ACK: DO_SET_MODE (Rover HOLD coasts to a stop as ArduRover does, sim/stops.py; MANUAL
hands over to a simulated pilot
who, after a reaction time, steers back on the TRUE position; AUTO resumes), arm/disarm (disarm:
throttle cut, the vehicle coasts to a stop). STATUSTEXT it receives is reassembled, kept with its simulated time
(``received_texts``) and forwarded, with every other received packet, to the other links.
Simulated time runs at ``speedup`` x wall clock; ``time_boot_ms`` follows simulated time.
Link faults: ``link_losses`` (nothing sent or received) and ``reboots`` (silent for a while,
then time_boot_ms and sequence numbers restart and the stream rates are back to the defaults).
``next_run`` starts another taxi run on the same autopilot (bench.soak: runs back to back), and
``link_factory`` lets the links be in-process ones (mavlink_io/memlink.py, harness/loopback.py).
With a signing key it signs all it sends and drops (and counts) what is not correctly signed
(sim/emulator_signing.py).
"""

from __future__ import annotations

import dataclasses
import math
import select
import signal
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np

from mavlink_io import messages as m
from mavlink_io.commands import ARM_FORCE_MAGIC, MavCmd, MavResult
from mavlink_io.connection import MavlinkLink
from mavlink_io.errors import MavlinkIOError
from mavlink_io.profiles import profile_info
from mavlink_io.statustext import StatusTextAssembler
from mavlink_io.tlog import TlogWriter
from mavlink_io.wire import Encoder
from sim.ads.emulation import departures, off_road
from sim.emulator_config import (  # noqa: F401 - re-exported: the emulator's public types
    EmulatorConfig,
    EmulatorSummary,
    FaultConfig,
    ReceivedText,
    config_from_args,
)
from sim.emulator_signing import SigningGate
from sim.emulator_telemetry import (
    DATA_STREAMS,
    DATA_STREAMS_ALL,
    DEFAULT_RATES_HZ,
    MEASURED_YAW_ERROR,
    TelemetryBuilder,
)
from sim.errors import SimError
from sim.stops import coast_for

CTE_THRESHOLD_M = 5.0
HE_THRESHOLD_RAD = math.radians(5.0)
_ARMED_FLAG = 128
_CUSTOM_MODE_FLAG = 1
_MAV_STATE_STANDBY, _MAV_STATE_ACTIVE = 3, 4


def _in(intervals: tuple[tuple[float, float], ...], t: float) -> bool:
    return any(a <= t < b for a, b in intervals)


class Emulator:
    """The emulated autopilot on one or more links (``conn`` first, then ``gcs``)."""

    def __init__(
        self,
        conn: str,
        config: EmulatorConfig | None = None,
        gcs: Sequence[str] = (),
        record: str | None = None,
        on_event: Callable[[float, str, str], None] | None = None,
        link_factory: Callable[..., MavlinkLink] | None = None,
    ) -> None:
        from sim.ads.emulation import make_world
        from sim.scenarios import sample_scenarios

        self.config = cfg = config or EmulatorConfig()
        if not cfg.speedup > 0:
            raise SimError(f"speedup = {cfg.speedup}: expected > 0")
        self.info = profile_info(cfg.profile)
        scenario = cfg.ads or cfg.scenario or sample_scenarios(1, cfg.seed)[0]
        self.world = make_world(scenario, cfg.seed)
        self.telemetry = TelemetryBuilder(
            self.world,
            cfg.mapping,
            MEASURED_YAW_ERROR.get(self.info.profile.value) if cfg.yaw_error else None,
            cfg.seed,
        )
        self._tlog = TlogWriter(record, clock_us=self.telemetry.unix_us) if record else None
        make = link_factory or MavlinkLink
        self.links = [
            make(c, cfg.system_id, cfg.component_id, recorder=self._tlog) for c in (conn, *gcs)
        ]
        self._enc = Encoder(cfg.system_id, cfg.component_id)
        self.signing = SigningGate(cfg.signing_key, self._enc, self.links, self._event)
        self._rng = np.random.default_rng([cfg.seed, 0xFA17])
        self.on_event = on_event
        self.custom_mode = self.info.mode("AUTO")
        self.armed = True
        self.intervals_s: dict[int, float | None] = {
            k: 1.0 / v for k, v in DEFAULT_RATES_HZ.items()
        }
        self._next_due: dict[int, float] = dict.fromkeys(self.intervals_s, 0.0)
        self._next_heartbeat = 0.0
        self._pilot_at: float | None = None
        self._assembler = StatusTextAssembler()
        self.received_texts: list[ReceivedText] = []
        self.mode_changes: list[tuple[float, str]] = []
        self.commands: list[tuple[float, int, int]] = []
        self.first_cte_violation_s: float | None = None
        self.first_he_violation_s: float | None = None
        self.max_abs_cte_m = abs(float(self.world.cte_m[0]))
        self.max_abs_he_rad = abs(float(self.world.he_rad[0]))
        self.left_runway = False
        self.first_departure_s: float | None = None
        self.pilot_took_over_s: float | None = None
        self.stopped_s: float | None = None
        self._ended_s: float | None = None
        self.packets_sent = self.packets_dropped = self.garbage_bursts = 0
        self.reboots_done = 0
        self._silent_until = -1.0  # rebooting until this simulated time
        self._reboots_due = sorted(cfg.faults.reboots)
        self._stop = False
        self._wall0: float | None = None
        self._t0 = 0.0
        self._closed = False

    # -- public -----------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self.world.t_s

    @property
    def finished(self) -> bool:
        cfg = self.config
        if self._stop:
            return True
        if cfg.duration_s is not None and self.t_s >= cfg.duration_s:
            return True
        return self._ended_s is not None and self.t_s >= self._ended_s + cfg.linger_s

    def stop(self) -> None:
        """Ask a running ``run``/``run_for`` to return (safe from a signal handler)."""
        self._stop = True

    def step(self) -> None:
        """One world step (``dt_s`` simulated): pilot, dynamics, telemetry, inbound packets."""
        w = self.world
        if self._pilot_at is not None and self.t_s >= self._pilot_at:
            w.pilot[0] = True
            self._pilot_at = None
            self.pilot_took_over_s = self.t_s
            self._event("pilot", "simulated pilot steering on the true position")
        w.step()
        self.telemetry.after_step()
        self._track_outcome()
        if self._reboots_due and self.t_s >= self._reboots_due[0]:
            self._reboots_due.pop(0)
            self.reboot()
        self._send_due()
        self._service(0.0)

    def reboot(self) -> None:
        """The autopilot reboots now: silent for ``faults.reboot_s``, then time_boot_ms and
        the sequence numbers start again and the stream rates are back to the defaults (or
        off with ``faults.streams_after_reboot=False``). The vehicle itself is unchanged."""
        f = self.config.faults
        self.reboots_done += 1
        self._silent_until = self.t_s + f.reboot_s
        self.telemetry.boot_t_s = self._silent_until
        cfg = self.config
        self._enc = Encoder(cfg.system_id, cfg.component_id)
        if cfg.signing_key is not None:
            from mavlink_io.signing import sign_encoder

            sign_encoder(self._enc, cfg.signing_key)
        for mid in self.intervals_s:
            on = f.streams_after_reboot
            self.intervals_s[mid] = 1.0 / DEFAULT_RATES_HZ[mid] if on else None
            self._next_due[mid] = self._silent_until
        self._next_heartbeat = self._silent_until
        self._event("reboot", f"silent for {f.reboot_s:g} s")

    def _silent(self) -> bool:
        """Nothing goes out or comes in: a link loss or a reboot in progress."""
        t = self.t_s
        return t < self._silent_until or _in(self.config.faults.link_losses, t)

    def next_run(self, scenario, seed: int, faults: FaultConfig | None = None) -> None:
        """Start another taxi run on the same autopilot (no reboot: time_boot_ms goes on, the
        stream rates asked for stay): a new world for ``scenario`` on ``seed``, fault times
        relative to its start. The aircraft was repositioned: the caller gives it time."""
        from sim.ads.emulation import make_world

        cfg = dataclasses.replace(
            self.config, seed=seed, scenario=scenario, faults=faults or FaultConfig()
        )
        boot_t = self.telemetry.boot_t_s - self.t_s  # the new world starts at t = 0
        # A reboot in progress goes on in the new world's time (its clock restarts when it
        # ends, after t = 0: until then the autopilot is silent, never a negative time_boot_ms).
        silent_until = self._silent_until - self.t_s if self._silent_until > self.t_s else -1.0
        self.config = cfg
        self.world = make_world(scenario, seed)
        self.telemetry = TelemetryBuilder(self.world, cfg.mapping)
        self.telemetry.boot_t_s = boot_t
        self._rng = np.random.default_rng([seed, 0xFA17])
        self.custom_mode = self.info.mode("AUTO")
        self.armed = True
        self._next_due = dict.fromkeys(self.intervals_s, 0.0)
        self._next_heartbeat = 0.0
        self._pilot_at = None
        self.first_cte_violation_s = self.first_he_violation_s = None
        self.max_abs_cte_m = abs(float(self.world.cte_m[0]))
        self.max_abs_he_rad = abs(float(self.world.he_rad[0]))
        self.left_runway = False
        self.first_departure_s = None
        self.pilot_took_over_s = self.stopped_s = self._ended_s = None
        self._silent_until = silent_until
        self._reboots_due = sorted(cfg.faults.reboots)
        self._wall0 = None

    def run_for(self, sim_s: float) -> None:
        """Step for ``sim_s`` simulated seconds at ``speedup`` x wall clock."""
        end = self.t_s + sim_s
        while self.t_s < end - 1e-9 and not self.finished:
            self._paced_step()

    def run(self) -> EmulatorSummary:
        """Step until finished; returns the summary."""
        while not self.finished:
            self._paced_step()
        return self.summary()

    def summary(self) -> EmulatorSummary:
        sc = self.world.scenarios[0]
        return EmulatorSummary(
            seed=self.config.seed,
            profile=self.info.profile.value,
            start_cte_m=sc.start_cte_m,
            start_he_deg=math.degrees(sc.start_he_rad),
            sim_time_s=round(self.t_s, 3),
            first_cte_violation_s=self.first_cte_violation_s,
            first_he_violation_s=self.first_he_violation_s,
            max_abs_cte_m=self.max_abs_cte_m,
            max_abs_he_deg=math.degrees(self.max_abs_he_rad),
            left_runway=self.left_runway,
            mode=self.info.mode_name(self.custom_mode),
            armed=self.armed,
            stopped_s=self.stopped_s,
            pilot_took_over_s=self.pilot_took_over_s,
            mode_changes=tuple(self.mode_changes),
            commands=tuple(self.commands),
            statustexts=tuple(self.received_texts),
            packets_sent=self.packets_sent,
            packets_dropped=self.packets_dropped,
            packets_received=sum(link.packets_received for link in self.links),
            garbage_bursts=self.garbage_bursts,
            signing=self.signing.enabled,
            rejected_unsigned=self.signing.rejected_unsigned,
            rejected_bad_signature=self.signing.rejected_bad_signature,
            departures=departures(self.world),
            first_departure_s=self.first_departure_s,
        )

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for link in self.links:
            link.close()
        if self._tlog is not None:
            self._tlog.close()

    def __enter__(self) -> Emulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- loop -------------------------------------------------------------------------------
    def _paced_step(self) -> None:
        if self._wall0 is None:
            self._wall0, self._t0 = time.monotonic(), self.t_s
        self.step()
        deadline = self._wall0 + (self.t_s - self._t0) / self.config.speedup
        while not self._stop:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            self._service(left)

    def _event(self, kind: str, detail: str) -> None:
        if self.on_event is not None:
            self.on_event(self.t_s, kind, detail)

    def _track_outcome(self) -> None:
        w, t = self.world, self.t_s
        cte, he = abs(float(w.cte_m[0])), abs(float(w.he_rad[0]))
        self.max_abs_cte_m = max(self.max_abs_cte_m, cte)
        self.max_abs_he_rad = max(self.max_abs_he_rad, he)
        if cte >= CTE_THRESHOLD_M and self.first_cte_violation_s is None:
            self.first_cte_violation_s = t
            self._event("violation", f"cte {float(w.cte_m[0]):+.2f} m")
        if he >= HE_THRESHOLD_RAD and self.first_he_violation_s is None:
            self.first_he_violation_s = t
            self._event("violation", f"he {math.degrees(float(w.he_rad[0])):+.2f} deg")
        self.left_runway |= cte > w.runway.width_m / 2
        if self.first_departure_s is None and off_road(w):  # the ADS car left the road
            self.first_departure_s = t
            self.left_runway = True
            self._event("departure", "the car left the road")
        if self.stopped_s is None and bool(w.stopped[0]) and bool(w.brake[0]):
            self.stopped_s = t
            self._event("stopped", f"at cte {float(w.cte_m[0]):+.2f} m")
        if self._ended_s is None and (bool(w.done[0]) or self.stopped_s is not None):
            self._ended_s = t

    # -- sending ----------------------------------------------------------------------------
    def _send(self, msg: m.OutMessage) -> None:
        if self._silent():  # a rebooting or cut-off autopilot sends (and records) nothing
            return
        raw = self._enc.encode(msg)
        if self._tlog is not None:
            self._tlog.write(raw)
        f = self.config.faults
        for link in self.links:
            if f.packet_loss and self._rng.random() < f.packet_loss:
                self.packets_dropped += 1
                continue
            link.send_raw(raw, record=False)
            self.packets_sent += 1

    def _send_due(self) -> None:
        t, f, tel = self.t_s, self.config.faults, self.telemetry
        if t >= self._next_heartbeat:
            self._next_heartbeat = t + 1.0
            base = _CUSTOM_MODE_FLAG | (_ARMED_FLAG if self.armed else 0)
            status = _MAV_STATE_ACTIVE if self.armed else _MAV_STATE_STANDBY
            self._send(
                m.Heartbeat(self.info.mav_type, self.info.autopilot, base, self.custom_mode, status)
            )
        gps_ok = not _in(f.gps_dropouts, t)
        for mid, interval in self.intervals_s.items():
            if interval is None or t < self._next_due[mid] - 1e-9:
                continue
            self._next_due[mid] = max(self._next_due[mid] + interval, t)
            self._send(tel.message(mid, gps_ok))
        if self.world.new_estimate[0] and not _in(f.estimator_silences, t):
            nan = bool(f.estimator_nan) and self._rng.random() < f.estimator_nan
            for msg in tel.estimator(nan):
                self._send(msg)
        if f.garbage_hz and self._rng.random() < f.garbage_hz * self.world.config.dt_s:
            self._garbage()

    def _garbage(self) -> None:
        if self._silent():  # no bytes at all while silent (its clock may not have restarted)
            return
        self.garbage_bursts += 1
        if self._rng.random() < 0.5:
            junk = self._rng.integers(0, 256, int(self._rng.integers(1, 48)), dtype=np.uint8)
            data = junk.tobytes()
        else:  # a truncated packet: valid start, missing tail
            raw = self._enc.encode(self.telemetry.message(next(iter(DEFAULT_RATES_HZ))))
            data = raw[: int(self._rng.integers(3, len(raw) - 1))]
        self.links[0].send_raw(data, record=False)

    # -- receiving --------------------------------------------------------------------------
    def _service(self, timeout_s: float) -> None:
        if timeout_s > 0:
            fds = [fd for fd in (getattr(lk._conn, "fd", None) for lk in self.links) if fd]
            try:
                select.select(fds, [], [], timeout_s)
            except (OSError, ValueError):
                time.sleep(min(timeout_s, 0.01))
        for i, link in enumerate(self.links):
            pkts = self.signing.packets(link)
            if self._silent():
                continue  # read and lost: nobody hears them
            for pkt in pkts:
                if pkt.bad:  # corrupt, or refused by signing (counted there); never routed
                    self.signing.rejected(pkt)
                    continue
                for j, other in enumerate(self.links):
                    if j != i:  # route like ArduPilot: what one link says, the others hear
                        other.send_raw(pkt.raw, record=False)
                self._handle(pkt, link)

    def _handle(self, pkt, link: MavlinkLink) -> None:
        msg = pkt.message()
        cfg = self.config
        if isinstance(msg, m.StatusText):
            for sev, text in self._assembler.feed(msg, (pkt.src_system, pkt.src_component)):
                rt = ReceivedText(self.t_s, int(sev), text, pkt.src_system, pkt.src_component)
                self.received_texts.append(rt)
                self._event(
                    "statustext", f"{sev.name} {pkt.src_system}/{pkt.src_component} {text!r}"
                )
        elif isinstance(msg, m.CommandLong):
            if msg.target_system in (0, cfg.system_id) and msg.target_component in (
                0,
                cfg.component_id,
            ):
                result = self._command(msg)
                self.commands.append((self.t_s, int(msg.command), int(result)))
                ack = m.CommandAck(msg.command, int(result), pkt.src_system, pkt.src_component)
                self._send(ack)
        elif isinstance(msg, m.RequestDataStream) and msg.target_system in (0, cfg.system_id):
            self._data_stream(msg)

    def _command(self, c: m.CommandLong) -> MavResult:
        w = self.world
        if c.command == MavCmd.DO_SET_MODE:
            if not int(c.params[0]) & _CUSTOM_MODE_FLAG:
                return MavResult.UNSUPPORTED
            mode = int(c.params[1])
            name = self.info.mode_name(mode)
            if name.startswith("MODE("):
                return MavResult.FAILED
            if mode != self.custom_mode:
                self.custom_mode = mode
                self.mode_changes.append((self.t_s, name))
                self._event("mode", name)
                if name == "HOLD":
                    w.begin_stop(0, coast_for(self.info.profile.value, "hold"))
                elif name == "MANUAL":
                    self._pilot_at = self.t_s + self.config.pilot_reaction_s
                elif name == "AUTO":
                    w.brake[0] = w.pilot[0] = False
            return MavResult.ACCEPTED
        if c.command == MavCmd.COMPONENT_ARM_DISARM:
            arm = c.params[0] >= 0.5
            limit = self.config.refuse_disarm_above_mps
            forced = c.params[1] == ARM_FORCE_MAGIC
            if not arm and not forced and limit is not None and float(w.speed_mps[0]) > limit:
                return MavResult.FAILED  # "thinks it is flying", as ArduPilot Plane answers
            if arm != self.armed:
                self.armed = arm
                self._event("arm" if arm else "disarm", "throttle cut, braking" if not arm else "")
                if not arm:
                    w.begin_stop(0, coast_for(self.info.profile.value, "disarm"))
            return MavResult.ACCEPTED
        if c.command == MavCmd.SET_MESSAGE_INTERVAL:
            if not self.config.message_interval_supported:
                return MavResult.UNSUPPORTED
            mid, us = int(c.params[0]), c.params[1]
            if mid not in self.intervals_s:
                return MavResult.DENIED
            if us < 0:
                self.intervals_s[mid] = None
            else:
                self.intervals_s[mid] = 1.0 / DEFAULT_RATES_HZ[mid] if us == 0 else us / 1e6
                self._next_due[mid] = self.t_s
            return MavResult.ACCEPTED
        if c.command == MavCmd.REQUEST_MESSAGE and int(c.params[0]) in self.intervals_s:
            self._send(self.telemetry.message(int(c.params[0])))
            return MavResult.ACCEPTED
        return MavResult.UNSUPPORTED

    def _data_stream(self, r: m.RequestDataStream) -> None:
        mids = (
            tuple(self.intervals_s)
            if r.stream_id == DATA_STREAMS_ALL
            else DATA_STREAMS.get(r.stream_id, ())
        )
        for mid in mids:
            if not r.start or r.rate_hz <= 0:
                self.intervals_s[mid] = None
            else:
                self.intervals_s[mid] = 1.0 / r.rate_hz
                self._next_due[mid] = self.t_s


def _print_event(t_s: float, kind: str, detail: str) -> None:
    print(f"t={t_s:8.2f} {kind.upper():10s} {detail}", flush=True)


def run(args) -> int:
    """`companion sim --conn ...`: run the emulator until the taxi run ends; print a summary
    (one JSON line, last on stdout). SIGTERM and Ctrl-C stop it cleanly (tlog closed)."""
    if not args.conn:
        raise SimError("--conn: expected a MAVLink connection, e.g. udpout:127.0.0.1:14550")
    emu = Emulator(args.conn, config_from_args(args), args.gcs, args.record, _print_event)
    previous = signal.signal(signal.SIGTERM, lambda *_: emu.stop())
    try:
        signed = " (signing on)" if emu.signing.enabled else ""
        _print_event(
            0.0, "start", f"{emu.info.profile.value} seed {emu.config.seed} on {args.conn}{signed}"
        )
        summary = emu.run()
    except KeyboardInterrupt:
        summary = emu.summary()
    finally:
        emu.close()
        signal.signal(signal.SIGTERM, previous)
    print(summary.to_json(), flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m sim.emulator --conn ... --seed S`: the same as `companion sim --conn`."""
    import argparse

    from sim.emulator_args import add_emulator_arguments

    p = argparse.ArgumentParser(prog="python -m sim.emulator", description=__doc__.split("\n")[0])
    p.add_argument("--seed", type=int, default=0, help="scenario and noise seed")
    add_emulator_arguments(p)
    args = p.parse_args(argv)
    try:
        return run(args)
    except (SimError, MavlinkIOError) as exc:
        sys.stderr.write(f"sim.emulator: error: {exc}\n")
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
