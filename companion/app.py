"""The live pipeline: MAVLink link -> mavlink_io Decoder -> MonitorCore -> actions.

``LiveMonitor(config, forecasters, options).run()`` owns the loop (KISS-ICP's ``pipeline``: the
core touches no socket or clock, this module does); ``start()`` / ``step()`` / ``close()`` are
the same loop one iteration at a time, for drivers on an injected clock (harness/loopback.py):

- learns the autopilot's system id from its first vehicle HEARTBEAT (or takes the pinned one,
  ``mavlink.autopilot_sysid``) and adopts it as its own, then sends the companion HEARTBEAT at
  1 Hz (MAV_TYPE_ONBOARD_CONTROLLER, never a GCS) and requests the telemetry streams
  (SET_MESSAGE_INTERVAL, falling back to REQUEST_DATA_STREAM), re-requesting any stream that
  goes quiet, and all of them after a reboot or a link loss (companion/live_link.py);
- commands only that autopilot: another vehicle is logged and ignored, unless following one
  is asked for (``mavlink.follow_new_autopilot``), which is announced to the pilot;
- decodes every packet into typed samples on the driver clock (monotonic ns, optionally scaled
  by ``time_scale`` when the autopilot is a simulator running faster than real time), feeds the
  core and polls it; every CycleResult goes to the JSONL cycle log and the ActionDispatcher
  (STATUSTEXT for what a pilot needs, the configured mode command for action requests, its
  COMMAND_ACK awaited by stepping the command state machine from this loop: nothing blocks);
- reports bad input (corrupt bytes, bad signatures, NaN estimates) as it is counted: a NOTICE
  STATUSTEXT at most every ``bad_input_report_s``; what is normal on a link (a GCS, a gimbal,
  another companion, positions before a GPS fix) is counted and logged, never sent to the pilot;
- survives link errors (a serial adapter unplugged, a TCP peer gone): reports, keeps
  monitoring its health, and reopens the link every ``reopen_s``;
- flushes the recordings (tlog, MCAP) at least every ``_FLUSH_S``: a kill loses at most that;
- ends when :meth:`stop` is called (SIGTERM / Ctrl-C via the CLI), after ``max_wall_s``, or
  when the link has been silent for ``idle_exit_s``, and returns a :class:`LiveSummary`.

Faults and what the monitor does about each: docs/FAULTS.md.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import IO

from companion.actions import ActionDispatcher, LinkTransport
from companion.config import MonitorConfig
from companion.cyclelog import CycleLogWriter
from companion.decisions import AlertKind, CycleResult, Requirement, Severity
from companion.live_io import McapRecorder, TlogRecorder
from companion.live_link import AutopilotWatch, LinkEvent, LinkFactory, ResilientLink
from companion.live_models import load_forecasters, warm_up
from companion.live_summary import BadInputReport, LiveSummary, SentAlert, format_cycle
from models.api import Forecaster

__all__ = ["LiveMonitor", "LiveOptions", "LiveSummary", "format_cycle", "load_forecasters"]

_RECV_WAIT_S = 0.01  # longest blocking wait for packets: bounds the loop's reaction time
# Days of uptime: the run keeps counts of everything and the latest alerts and events only
# (the summary's lists), so its memory does not grow with time.
_KEEP = 1000
_FLUSH_S = 0.5  # recordings reach the file at least this often (wall clock)
_RESTART_STREAMS_NS = 5_000_000_000  # streams are requested again at most this often


@dataclass(frozen=True)
class LiveOptions:
    """How the live driver runs. Durations in seconds: ``*_wall_s`` and ``reopen_s`` wall
    clock, the others on the driver clock (wall clock x ``time_scale``)."""

    conn: str
    action_enabled: bool = True
    time_scale: float = 1.0
    system_id: int | None = None  # pin the autopilot's system id instead of learning it
    follow_new_autopilot: bool = False  # after link_lost_s of silence, follow another vehicle
    max_wall_s: float | None = None
    idle_exit_s: float | None = None  # stop when nothing was received this long (after the first)
    bad_input_report_s: float = 5.0
    link_lost_s: float = 3.0  # no autopilot HEARTBEAT this long -> "link lost" event
    reopen_s: float = 1.0  # a failed link is reopened this often
    record_tlog: str | None = None
    record_mcap: str | None = None


_SUMMARY_BAD = (
    "bad_data",
    "no_fix_positions",
    "peer_heartbeats",
    "foreign_heartbeats",
    "foreign_messages",
    "crc_errors",
    "bad_signatures",
    "unknown_messages",
    "estimator_nan",
    "estimator_unpaired",
    "estimator_duplicates",
    "estimator_out_of_order",
    "estimator_restarts",
)


class LiveMonitor:
    """The live driver around one :class:`companion.core.MonitorCore` (module docstring).

    ``on_cycle(result, now_ns)``, ``on_event(t_ns, kind, detail)`` and ``on_sample(sample)``
    let the CLI and the demo print and collect; ``log_stream`` receives the JSONL cycle log.
    ``wall_ns`` is the wall clock, ``sleep(s)`` how the loop waits while its link is down, and
    ``link_factory(conn, source_system, source_component)`` opens the link (default: a
    ``mavlink_io.connection.MavlinkLink``); tests and harness/loopback.py inject all three.
    """

    def __init__(
        self,
        config: MonitorConfig,
        forecasters: Mapping[Requirement, Forecaster],
        options: LiveOptions,
        log_stream: IO[str] | None = None,
        on_cycle: Callable[[CycleResult, int], None] | None = None,
        on_event: Callable[[int, str, str], None] | None = None,
        wall_ns: Callable[[], int] = time.monotonic_ns,
        on_sample: Callable[[object], None] | None = None,
        link_factory: LinkFactory | None = None,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        from companion.core import MonitorCore

        warm_up(forecasters)
        if not options.time_scale > 0:
            from companion.errors import CompanionError

            raise CompanionError(f"time_scale={options.time_scale}: expected > 0")
        self.config = config
        self.options = options
        self.core = MonitorCore(config, forecasters)
        self._log = CycleLogWriter(log_stream) if log_stream is not None else None
        self._on_cycle = on_cycle
        self._on_event = on_event
        self._on_sample = on_sample
        self._wall_ns = wall_ns
        self._sleep = sleep
        self._factory = link_factory
        self._wall0 = wall_ns()
        self._stop_reason: str | None = None
        self.cycles = 0
        self.alerts: deque[SentAlert] = deque(maxlen=_KEEP)  # the latest; counts below
        self.events: deque[tuple[int, str, str]] = deque(maxlen=_KEEP)
        self.alert_counts: dict[str, int] = {}  # by AlertKind value
        self._health_raised = 0
        self._outcomes_seen = 0  # dispatcher outcomes already reported as ACTION events
        self.health_seen: set[str] = set()
        self.last_result: CycleResult | None = None
        self._started = False

    # -- clock ------------------------------------------------------------------------------------
    def now_ns(self) -> int:
        """Driver clock: ns since start, scaled by ``time_scale`` (1: the monotonic clock),
        in whole microseconds so a tlog (us stamps) replays with exactly these times."""
        return int((self._wall_ns() - self._wall0) * self.options.time_scale) // 1000 * 1000

    def stop(self, reason: str = "stop") -> None:
        """Ask :meth:`run` to return after the current iteration (signal-handler safe)."""
        if self._stop_reason is None:
            self._stop_reason = reason

    @property
    def stopped(self) -> bool:
        return self._stop_reason is not None

    def _event(self, t_ns: int, kind: str, detail: str) -> None:
        self.events.append((t_ns, kind, detail))
        if self._on_event is not None:
            self._on_event(t_ns, kind, detail)

    # -- the loop ---------------------------------------------------------------------------------
    def run(self) -> LiveSummary:
        self.start()
        try:
            while self._stop_reason is None:
                self.step()
            return self.summary()
        finally:
            self.close()

    def start(self) -> None:
        """Open the recordings and the link; a link that cannot be opened raises
        mavlink_io.errors.MavlinkIOError (one line on the CLI)."""
        from companion.live_link import default_factory
        from mavlink_io.decode import Decoder
        from mavlink_io.identity import HeartbeatSchedule, check_component_id
        from mavlink_io.tlog import TlogWriter

        cfg, opt = self.config, self.options
        comp = check_component_id(cfg.mavlink.component_id)
        # Logs are stamped with the driver clock (plus the Unix time at start), the same t the
        # core saw, so `companion replay` of a recording repeats the live decisions.
        epoch_ns = time.time_ns() // 1000 * 1000
        self._recorders: list = []
        if opt.record_tlog:
            self._recorders.append(TlogRecorder(TlogWriter(opt.record_tlog), epoch_ns))
        if opt.record_mcap:
            self._recorders.append(McapRecorder(opt.record_mcap, epoch_ns))
        self._link = ResilientLink(
            opt.conn,
            self._factory or default_factory,
            (opt.system_id or 1, comp),
            self._recorders,
            self.now_ns,
            self._wall_ns,
            int(opt.reopen_s * 1e9),
            lambda kind, detail: self._event(self.now_ns(), kind, detail),
        )
        self._started = True
        if cfg.mavlink.signing_key is not None:
            from mavlink_io.signing import load_signing_key

            self._link.setup_signing(load_signing_key(cfg.mavlink.signing_key))
        self._decoder = Decoder(cfg.mavlink.estimator, autopilot_system=opt.system_id)
        self._dispatcher = ActionDispatcher(
            LinkTransport(self._link),
            cfg.action.profile,
            cfg.action.action,
            enabled=opt.action_enabled,
            ack_timeout_ns=int(1e9),
        )
        self._heartbeat = HeartbeatSchedule()
        self._watch = AutopilotWatch(
            opt.system_id, opt.follow_new_autopilot, int(opt.link_lost_s * 1e9)
        )
        self._streams = None
        self._streams_restarted: int | None = None
        self._heartbeats = 0
        self._last_rx_wall: int | None = None
        self._report_every = int(opt.bad_input_report_s * 1e9)
        self._next_report = self._report_every
        self._bad = BadInputReport()
        self._next_flush = self._wall_ns() + int(_FLUSH_S * 1e9)
        self._outcomes_seen = 0  # this run's dispatcher starts empty
        self._event(0, "start", f"listening on {opt.conn}")

    def step(self) -> None:
        """One iteration: receive, decode, feed, poll, send what is due."""
        opt, link = self.options, self._link
        pkts = link.recv(_RECV_WAIT_S)
        if not link.up:
            self._sleep(_RECV_WAIT_S)  # nothing to wait on while the link is being reopened
        wall = self._wall_ns()
        # One receive time per batch: its samples are fed, then the core is polled at that
        # time (replay.driver does the same with a log's stamps).
        t = self.now_ns()
        if pkts:
            self._last_rx_wall = wall
            link.record_received(pkts, t)
        for pkt in pkts:
            self._packet(pkt, t)
        result = self.core.poll(t)
        if result is not None:
            self._handle(result, t)
        if link.poll():
            self._apply([LinkEvent("link", "reopened", restart_streams=True)], t)
        if self._watch.target is not None:
            for hb in self._heartbeat.poll(t):
                if link.send(hb) is not None:
                    self._heartbeats += 1
            for req in self._streams.poll(t):
                link.send(req)
            self._dispatcher.poll(t)
            self._report_outcomes(t)
            self._apply(self._watch.poll(t), t)
        if t >= self._next_report:
            self._next_report = t + self._report_every
            self._report_bad_input(t)
        if wall >= self._next_flush:
            self._next_flush = wall + int(_FLUSH_S * 1e9)
            self._flush()
        if opt.max_wall_s is not None and wall - self._wall0 >= opt.max_wall_s * 1e9:
            self.stop("max duration")
        if (
            opt.idle_exit_s is not None
            and self._last_rx_wall is not None
            and wall - self._last_rx_wall >= opt.idle_exit_s * 1e9
        ):
            self.stop("link idle")

    def _packet(self, pkt, t: int) -> None:
        watch, decoder = self._watch, self._decoder
        samples = decoder.decode(pkt, t)
        if pkt.name == "HEARTBEAT":
            self._apply(watch.on_heartbeat(pkt, t), t)
        if watch.target is None and decoder.autopilot_component is not None:
            self._learn((decoder.autopilot_system, decoder.autopilot_component), t)
        target = watch.target
        from_ap = target is not None and pkt.src_system == target[0]
        if from_ap and self._streams is not None:
            self._streams.on_message(pkt.msg_id, t)
        if pkt.name == "COMMAND_ACK" and from_ap:
            ack = pkt.message()
            if ack is not None:
                self._dispatcher.on_ack(ack, t)
                self._report_outcomes(t)
                if self._streams is not None:
                    self._streams.on_ack(ack, t)
        for s in samples:
            if self._on_sample is not None:
                self._on_sample(s)
            boot_ms = getattr(s, "time_boot_ms", None)  # PositionFix, Attitude
            if boot_ms is not None:
                self._apply(watch.on_boot_ms(boot_ms), t)
            result = self.core.feed(s)
            if result is not None:
                self._handle(result, t)

    def _learn(self, target: tuple[int, int], t: int) -> None:
        from mavlink_io.streams import StreamRequester

        self._link.set_source_system(target[0])
        self._dispatcher.set_target(*target, own_system=target[0])
        self._streams = StreamRequester(*target)
        self._apply(self._watch.learnt(*target, t), t)

    def _apply(self, events: list[LinkEvent], t: int) -> None:
        for ev in events:
            self._event(t, ev.kind, ev.detail)
            if ev.new_target is not None:
                self._decoder.learn_autopilot(*ev.new_target)
                self._link.set_source_system(ev.new_target[0])
                self._dispatcher.set_target(*ev.new_target, own_system=ev.new_target[0])
                from mavlink_io.streams import StreamRequester

                self._streams = StreamRequester(*ev.new_target)
            elif ev.restart_streams and self._streams is not None:
                last = self._streams_restarted
                if last is None or t - last >= _RESTART_STREAMS_NS:  # a flood never floods back
                    self._streams_restarted = t
                    self._streams.restart()
            if ev.pilot is not None:
                self._dispatcher.transport.send_statustext(ev.pilot, ev.detail, t)

    def summary(self) -> LiveSummary:
        """What the run did so far (the final one after the last :meth:`step`)."""
        self._report_bad_input(self.now_ns())
        streams, dispatcher = self._streams, self._dispatcher
        st = streams.stats if streams is not None else None
        ds = self._decoder.stats
        kinds = self.alert_counts
        return LiveSummary(
            conn=self.options.conn,
            wall_s=(self._wall_ns() - self._wall0) / 1e9,
            cycles=self.cycles,
            autopilot=self._watch.target,
            warnings=kinds.get(AlertKind.PREDICTED_VIOLATION.value, 0),
            criticals=kinds.get(AlertKind.ESCALATION.value, 0),
            health_alerts=self._health_raised,
            alerts=tuple(self.alerts),
            actions=tuple(dispatcher.outcomes),
            heartbeats_sent=self._heartbeats,
            stream_requests=st.requests_sent if st else 0,
            stream_rerequests=st.rerequests if st else 0,
            stream_method=st.method.value if st else None,
            packets_received=self._link.packets_received,
            bad_input={k: getattr(ds, k) for k in _SUMMARY_BAD},
            health_final=self.last_result.health.state.value if self.last_result else None,
            health_issues_seen=tuple(sorted(self.health_seen)),
            stopped_by=self._stop_reason or "stop",
            events=tuple(self.events),
            link={
                "failures": self._link.failures,
                "reopens": self._link.reopens,
                "losses": self._watch.losses,
                "reboots": self._watch.reboots,
                "retargets": self._watch.retargets,
                "peers": len(self._watch.peers),
                "other_vehicles": len(self._watch.other_vehicles),
            },
        )

    def _flush(self) -> None:
        for r in self._recorders:
            r.flush()
        if self._log is not None:
            self._log.flush()

    def close(self) -> None:
        """Close the link, the recordings and the cycle log (idempotent)."""
        if not self._started:
            return
        self._started = False
        self._link.close()
        for r in self._recorders:
            r.close()
        if self._log is not None:
            self._log.close()

    def _handle(self, result: CycleResult, now_ns: int) -> None:
        self.cycles += 1
        self.last_result = result
        for issue in result.health.issues:
            self.health_seen.add(issue.value)
        for a in result.alerts:
            k = a.kind.value
            self.alert_counts[k] = self.alert_counts.get(k, 0) + 1
            if a.kind is AlertKind.HEALTH and a.severity <= Severity.WARNING:
                self._health_raised += 1
            self.alerts.append(
                SentAlert(
                    now_ns,
                    int(a.severity),
                    a.kind.value,
                    a.requirement.value if a.requirement else None,
                    a.text,
                )
            )
        self._dispatcher.handle(result, now_ns)
        if self._log is not None:
            self._log.write(result)
        if self._on_cycle is not None:
            self._on_cycle(result, now_ns)

    def _report_outcomes(self, now_ns: int) -> None:
        """One event line per finished action command: the operator sees at once whether the
        autopilot took it, not only in the final summary."""
        dispatcher = self._dispatcher
        if len(dispatcher.outcomes) == self._outcomes_seen:
            return  # the usual tick: nothing finished
        from mavlink_io.commands import MavResult

        new = dispatcher.outcomes[self._outcomes_seen :]
        self._outcomes_seen = len(dispatcher.outcomes)
        for o in new:
            if o.suppressed or o.result is None:
                continue
            text = f"{o.action.value.upper()} {o.result.name} after {o.attempts} attempt(s)"
            if o.result is MavResult.TIMEOUT:
                text += ": no COMMAND_ACK (link down, or a signing-key mismatch?)"
            self._event(now_ns, "action", text)

    def _report_bad_input(self, now_ns: int) -> None:
        log, pilot = self._bad.delta(self._decoder.stats)
        if log:
            self._event(now_ns, "bad-input", log)
        if pilot:
            self._dispatcher.transport.send_statustext(int(Severity.NOTICE), pilot, now_ns)
