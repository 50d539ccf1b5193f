"""The live pipeline: MAVLink link -> mavlink_io Decoder -> MonitorCore -> actions.

``LiveMonitor(config, forecasters, options).run()`` owns the loop (KISS-ICP's ``pipeline``: the
core touches no socket or clock, this module does):

- learns the autopilot's system id from its first vehicle HEARTBEAT and adopts it as its own,
  then sends the companion HEARTBEAT at 1 Hz (MAV_TYPE_ONBOARD_CONTROLLER, never a GCS) and
  requests the telemetry streams (SET_MESSAGE_INTERVAL, falling back to REQUEST_DATA_STREAM),
  re-requesting any stream that goes quiet;
- decodes every packet into typed samples on the driver clock (monotonic ns, optionally scaled
  by ``time_scale`` when the autopilot is a simulator running faster than real time), feeds the
  core and polls it; every CycleResult goes to the JSONL cycle log and the ActionDispatcher
  (STATUSTEXT for alerts, the configured mode command for action requests, its COMMAND_ACK
  awaited by stepping the command state machine from this loop: nothing blocks);
- reports bad input (corrupt bytes, no-fix positions, NaN estimates, foreign heartbeats) as it
  is counted: a NOTICE STATUSTEXT at most every ``bad_input_report_s`` and the final summary;
- ends when :meth:`stop` is called (SIGTERM / Ctrl-C via the CLI), after ``max_wall_s``, or
  when the link has been silent for ``idle_exit_s``, and returns a :class:`LiveSummary`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import IO

from companion.actions import ActionDispatcher, LinkTransport
from companion.config import MonitorConfig
from companion.cyclelog import CycleLogWriter
from companion.decisions import AlertKind, CycleResult, Requirement, Severity
from companion.live_io import McapRecorder, RecordingLink, TlogRecorder, is_vehicle
from companion.live_summary import LiveSummary, SentAlert, format_cycle
from models.api import Forecaster

__all__ = ["LiveMonitor", "LiveOptions", "LiveSummary", "format_cycle", "load_forecasters"]

_RECV_WAIT_S = 0.01  # longest blocking wait for packets: bounds the loop's reaction time


@dataclass(frozen=True)
class LiveOptions:
    """How the live driver runs. Durations in seconds: ``*_wall_s`` wall clock, the others on
    the driver clock (wall clock x ``time_scale``)."""

    conn: str
    action_enabled: bool = True
    time_scale: float = 1.0
    system_id: int | None = None  # fix the autopilot's system id instead of learning it
    max_wall_s: float | None = None
    idle_exit_s: float | None = None  # stop when nothing was received this long (after the first)
    bad_input_report_s: float = 5.0
    link_lost_s: float = 3.0  # no autopilot HEARTBEAT this long -> "link lost" event
    record_tlog: str | None = None
    record_mcap: str | None = None


_BAD_KEYS = ("bad_data", "no_fix_positions", "foreign_heartbeats", "foreign_messages")


class LiveMonitor:
    """The live driver around one :class:`companion.core.MonitorCore` (module docstring).

    ``on_cycle(result, now_ns)``, ``on_event(t_ns, kind, detail)`` and ``on_sample(sample)``
    let the CLI and the demo print and collect; ``log_stream`` receives the JSONL cycle log.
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
        self._wall0 = wall_ns()
        self._stop_reason: str | None = None
        self.cycles = 0
        self.alerts: list[SentAlert] = []
        self.events: list[tuple[int, str, str]] = []
        self._outcomes_seen = 0  # dispatcher outcomes already reported as ACTION events
        self.health_seen: set[str] = set()
        self.last_result: CycleResult | None = None

    # -- clock ------------------------------------------------------------------------------------
    def now_ns(self) -> int:
        """Driver clock: ns since start, scaled by ``time_scale`` (1: the monotonic clock),
        in whole microseconds so a tlog (us stamps) replays with exactly these times."""
        return int((self._wall_ns() - self._wall0) * self.options.time_scale) // 1000 * 1000

    def stop(self, reason: str = "stop") -> None:
        """Ask :meth:`run` to return after the current iteration (signal-handler safe)."""
        if self._stop_reason is None:
            self._stop_reason = reason

    def _event(self, t_ns: int, kind: str, detail: str) -> None:
        self.events.append((t_ns, kind, detail))
        if self._on_event is not None:
            self._on_event(t_ns, kind, detail)

    # -- the loop ---------------------------------------------------------------------------------
    def run(self) -> LiveSummary:
        from mavlink_io.connection import MavlinkLink
        from mavlink_io.decode import Decoder
        from mavlink_io.identity import HeartbeatSchedule, check_component_id
        from mavlink_io.tlog import TlogWriter

        cfg, opt = self.config, self.options
        comp = check_component_id(cfg.mavlink.component_id)
        # Logs are stamped with the driver clock (plus the Unix time at start), the same t the
        # core saw, so `companion replay` of a recording repeats the live decisions.
        epoch_ns = time.time_ns() // 1000 * 1000
        tlog = TlogRecorder(TlogWriter(opt.record_tlog), epoch_ns) if opt.record_tlog else None
        mcap = McapRecorder(opt.record_mcap, epoch_ns) if opt.record_mcap else None
        self._recorders = [r for r in (tlog, mcap) if r is not None]
        link = RecordingLink(
            MavlinkLink(opt.conn, opt.system_id or 1, comp), self._recorders, self.now_ns
        )
        try:
            if cfg.mavlink.signing_key is not None:
                from mavlink_io.signing import load_signing_key

                link.setup_signing(load_signing_key(cfg.mavlink.signing_key))
            decoder = Decoder(cfg.mavlink.estimator, autopilot_system=opt.system_id)
            dispatcher = ActionDispatcher(
                LinkTransport(link),
                cfg.action.profile,
                cfg.action.action,
                enabled=opt.action_enabled,
                ack_timeout_ns=int(1e9),
            )
            heartbeat = HeartbeatSchedule()
            return self._loop(link, decoder, dispatcher, heartbeat)
        finally:
            link.close()
            for r in self._recorders:
                r.close()
            if self._log is not None:
                self._log.close()

    def _loop(self, link, decoder, dispatcher: ActionDispatcher, heartbeat) -> LiveSummary:
        from mavlink_io.streams import StreamRequester

        opt = self.options
        self._event(0, "start", f"listening on {opt.conn}")
        streams: StreamRequester | None = None
        autopilot: tuple[int, int] | None = None
        heartbeats = 0
        last_rx_wall: int | None = None
        last_ap_hb: int | None = None
        link_lost = False
        report_every = int(opt.bad_input_report_s * 1e9)
        next_report = report_every
        reported = dict.fromkeys((*_BAD_KEYS, "bad_signatures", "estimator_nan"), 0)
        self._outcomes_seen = 0  # this run's dispatcher starts empty
        while self._stop_reason is None:
            pkts = link.recv(timeout_s=_RECV_WAIT_S)
            wall = self._wall_ns()
            # One receive time per batch: its samples are fed, then the core is polled at that
            # time (replay.driver does the same with a log's stamps).
            t = self.now_ns()
            if pkts:
                last_rx_wall = wall
                link.record_received(pkts, t)
            for pkt in pkts:
                samples = decoder.decode(pkt, t)
                if (
                    autopilot is not None
                    and pkt.name == "HEARTBEAT"
                    and (pkt.src_system, pkt.src_component) != autopilot
                    and opt.system_id is None
                    and (last_ap_hb is None or t - last_ap_hb > opt.link_lost_s * 1e9)
                    and is_vehicle(pkt)
                ):
                    # The first heartbeat may have come from the wrong vehicle (or the
                    # autopilot rebooted with another id): follow the one that is alive.
                    decoder.learn_autopilot(pkt.src_system, pkt.src_component)
                    self._event(t, "autopilot", f"{autopilot} silent; following {pkt.src_system}")
                    autopilot = None
                if autopilot is None and decoder.autopilot_system is not None:
                    autopilot = (decoder.autopilot_system, decoder.autopilot_component or 1)
                    link.set_source_system(autopilot[0])
                    dispatcher.set_target(*autopilot, own_system=autopilot[0])
                    streams = StreamRequester(*autopilot)
                    last_ap_hb = t if pkt.name == "HEARTBEAT" else None
                    self._event(t, "autopilot", f"system {autopilot[0]} component {autopilot[1]}")
                from_ap = autopilot is not None and pkt.src_system == autopilot[0]
                if from_ap and streams is not None:
                    streams.on_message(pkt.msg_id, t)
                if pkt.name == "COMMAND_ACK" and from_ap:
                    ack = pkt.message()
                    if ack is not None:
                        dispatcher.on_ack(ack, t)
                        self._report_outcomes(dispatcher, t)
                        if streams is not None:
                            streams.on_ack(ack, t)
                for s in samples:
                    if self._on_sample is not None:
                        self._on_sample(s)
                    if type(s).__name__ == "VehicleState":
                        last_ap_hb = t
                    result = self.core.feed(s)
                    if result is not None:
                        self._handle(result, dispatcher, t)
            now = t
            result = self.core.poll(now)
            if result is not None:
                self._handle(result, dispatcher, now)
            if autopilot is not None:
                for hb in heartbeat.poll(now):
                    link.send(hb)
                    heartbeats += 1
                for req in streams.poll(now):
                    link.send(req)
                dispatcher.poll(now)
                self._report_outcomes(dispatcher, now)
                silent = last_ap_hb is None or now - last_ap_hb > opt.link_lost_s * 1e9
                if silent != link_lost:
                    link_lost = silent
                    self._event(now, "link", "autopilot heartbeat lost" if silent else "regained")
            if now >= next_report:
                next_report = now + report_every
                self._report_bad_input(decoder, reported, dispatcher, now)
            if opt.max_wall_s is not None and wall - self._wall0 >= opt.max_wall_s * 1e9:
                self.stop("max duration")
            if (
                opt.idle_exit_s is not None
                and last_rx_wall is not None
                and wall - last_rx_wall >= opt.idle_exit_s * 1e9
            ):
                self.stop("link idle")
        self._report_bad_input(decoder, reported, dispatcher, self.now_ns())
        st = streams.stats if streams is not None else None
        ds = decoder.stats
        bad = {
            k: getattr(ds, k)
            for k in (*_BAD_KEYS, "crc_errors", "bad_signatures", "unknown_messages")
        }
        bad["estimator_nan"] = ds.estimator_nan
        bad["estimator_unpaired"] = ds.estimator_unpaired
        kinds = [a.kind for a in self.alerts]
        return LiveSummary(
            conn=opt.conn,
            wall_s=(self._wall_ns() - self._wall0) / 1e9,
            cycles=self.cycles,
            autopilot=autopilot,
            warnings=kinds.count(AlertKind.PREDICTED_VIOLATION.value),
            criticals=kinds.count(AlertKind.ESCALATION.value),
            health_alerts=sum(
                1
                for a in self.alerts
                if a.kind == AlertKind.HEALTH.value and a.severity <= int(Severity.WARNING)
            ),
            alerts=tuple(self.alerts),
            actions=tuple(dispatcher.outcomes),
            heartbeats_sent=heartbeats,
            stream_requests=st.requests_sent if st else 0,
            stream_rerequests=st.rerequests if st else 0,
            stream_method=st.method.value if st else None,
            packets_received=link.packets_received,
            bad_input=bad,
            health_final=self.last_result.health.state.value if self.last_result else None,
            health_issues_seen=tuple(sorted(self.health_seen)),
            stopped_by=self._stop_reason or "stop",
            events=tuple(self.events),
        )

    def _handle(self, result: CycleResult, dispatcher: ActionDispatcher, now_ns: int) -> None:
        self.cycles += 1
        self.last_result = result
        for issue in result.health.issues:
            self.health_seen.add(issue.value)
        for a in result.alerts:
            if a.kind is AlertKind.EPISODE and "started" in a.text:
                dispatcher.reset()
            self.alerts.append(
                SentAlert(
                    now_ns,
                    int(a.severity),
                    a.kind.value,
                    a.requirement.value if a.requirement else None,
                    a.text,
                )
            )
        dispatcher.handle(result, now_ns)
        if self._log is not None:
            self._log.write(result)
        if self._on_cycle is not None:
            self._on_cycle(result, now_ns)

    def _report_outcomes(self, dispatcher: ActionDispatcher, now_ns: int) -> None:
        """One event line per finished action command: the operator sees at once whether the
        autopilot took it, not only in the final summary."""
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

    def _report_bad_input(self, decoder, reported: dict, dispatcher, now_ns: int) -> None:
        ds = decoder.stats
        delta = {k: getattr(ds, k) - reported[k] for k in reported}
        if not any(delta.values()):
            return
        for k in reported:
            reported[k] = getattr(ds, k)
        short = {
            "bad_data": "bad",
            "bad_signatures": "bad-signature (key?)",
            "no_fix_positions": "nofix",
            "foreign_heartbeats": "foreignHB",
            "foreign_messages": "foreign",
            "estimator_nan": "NaN est",
        }
        text = "Link: " + " ".join(f"{v} {short[k]}" for k, v in delta.items() if v)
        self._event(now_ns, "bad-input", text)
        dispatcher.transport.send_statustext(int(Severity.NOTICE), text[:50], now_ns)


def warm_up(forecasters: Mapping[Requirement, Forecaster], calls: int = 3) -> None:
    """Run each forecaster on a neutral window ``calls`` times before the loop starts: the
    first calls of a TorchScript model profile and optimise the graph (~100 ms each) and the
    first NumPy engine call touches its weights and buffers, none of which may land on the
    first live control cycles."""
    import numpy as np

    from models.api import Window

    for f in forecasters.values():
        sp = f.spec
        k = sp.context_length
        sch = sp.schema
        w = Window(
            np.zeros(k),
            np.zeros((k, len(sch.past_real))),
            np.zeros(len(sch.static_cat), dtype=np.int64),
            np.zeros(len(sch.static_real)),
        )
        for _ in range(calls):
            f.predict(w)


def load_forecasters(
    config: MonitorConfig, test_forecaster: bool = False
) -> tuple[dict[Requirement, Forecaster], dict[str, str]]:
    """The forecasters the config names (``requirements.<r>.model``: ``default:<r>`` = the
    shipped artifact, or a path), keyed by requirement, and a {requirement: description} map
    saying which model serves each (for logs and summaries).

    ``test_forecaster`` substitutes companion.testing_forecaster's analytic trend model: for
    plumbing tests only, and the description says so. A missing or mismatched artifact raises
    models.errors.ArtifactError (one line on the CLI).
    """
    out: dict[Requirement, Forecaster] = {}
    names: dict[str, str] = {}
    for req in config.enabled_requirements:
        if test_forecaster:
            from companion.testing_forecaster import TrendForecaster

            out[req] = TrendForecaster(req.value, min_sigma=0.15 if req is Requirement.CTE else 0.3)
            names[req.value] = "analytic-trend (TEST ONLY, not a trained model)"
            continue
        from companion.slots import check_spec
        from models.artifact import load, resolve
        from models.errors import ArtifactError

        spec = config.requirement(req).model
        fc = load(spec)
        why = check_spec(req, fc, config.policy_for(req).quantile)
        if why:
            raise ArtifactError(
                f"{resolve(spec)}: cannot serve {req.value} with the monitor's live inputs: {why}"
            )
        out[req] = fc
        names[req.value] = f"{fc.spec.kind} ({resolve(spec)})"
    return out, names
