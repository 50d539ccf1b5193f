"""What a live run reports: the sent alerts, the run summary (JSON and one line) and the
console line per control cycle."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from companion.actions import ActionOutcome
from companion.decisions import CycleResult, Severity


@dataclass(frozen=True)
class SentAlert:
    t_ns: int
    severity: int
    kind: str
    requirement: str | None
    text: str


@dataclass(frozen=True)
class LiveSummary:
    """What one live run did. Times are driver-clock ns since the run started."""

    conn: str
    wall_s: float
    cycles: int
    autopilot: tuple[int, int] | None
    warnings: int  # predicted-violation WARNINGs
    criticals: int  # escalations (CRITICAL, with the action request)
    health_alerts: int  # health issues raised (WARNING or worse)
    alerts: tuple[SentAlert, ...]
    actions: tuple[ActionOutcome, ...]
    heartbeats_sent: int
    stream_requests: int
    stream_rerequests: int
    stream_method: str | None
    packets_received: int
    bad_input: dict[str, int]
    health_final: str | None
    health_issues_seen: tuple[str, ...]
    stopped_by: str
    events: tuple[tuple[int, str, str], ...] = field(default=())
    # link faults: failures/reopens of the transport, heartbeat losses, reboots, retargets,
    # peers (GCS, companions...) and other vehicles heard
    link: dict[str, int] = field(default_factory=dict)

    @property
    def first_warning_ns(self) -> int | None:
        ts = [a.t_ns for a in self.alerts if a.kind in ("predicted_violation", "escalation")]
        return min(ts) if ts else None

    def to_json_dict(self) -> dict:
        d = asdict(self)
        d["actions"] = [
            {
                "t_ns": a.t_ns,
                "requirement": a.requirement.value,
                "action": a.action.value,
                "command": a.command,
                "result": a.result.name if a.result is not None else None,
                "attempts": a.attempts,
                "done_t_ns": a.done_t_ns,
                "suppressed": a.suppressed,
            }
            for a in self.actions
        ]
        d["first_warning_ns"] = self.first_warning_ns
        return d

    def line(self) -> str:
        """The one-line summary printed when the run ends."""
        acts = ", ".join(
            f"{a.action.value.upper()} {'suppressed' if a.suppressed else a.result.name if a.result is not None else 'pending'}"
            for a in self.actions
        )
        bad = ", ".join(f"{k} {v}" for k, v in self.bad_input.items() if v) or "none"
        ap = f"{self.autopilot[0]}/{self.autopilot[1]}" if self.autopilot else "never heard"
        return (
            f"companion: {self.cycles} cycles in {self.wall_s:.1f} s; autopilot {ap}; "
            f"{self.warnings} breach WARNING, {self.criticals} CRITICAL, "
            f"{self.health_alerts} health alert(s); "
            f"actions: {acts or 'none'}; bad input: {bad}; health {self.health_final}; "
            f"stopped by {self.stopped_by}"
        )


class BadInputReport:
    """What changed in the decoder's bad-input counters since the last report: a log line for
    all of it, and the text for the pilot (a NOTICE STATUSTEXT) for what a pilot should know
    (corrupt bytes, bad signatures, NaN estimates). Positions without a fix and telemetry of
    other systems are normal on a link: the log only."""

    PILOT = {
        "bad_data": "bad",
        "bad_signatures": "bad-signature (key?)",
        "estimator_nan": "NaN est",
    }
    LOG = {"no_fix_positions": "nofix", "foreign_messages": "foreign"}

    def __init__(self) -> None:
        self._seen = dict.fromkeys((*self.PILOT, *self.LOG), 0)

    def delta(self, stats) -> tuple[str | None, str | None]:
        """(log line or None, pilot text or None) for ``stats`` (a DecoderStats) now."""
        seen = self._seen
        delta = {k: getattr(stats, k) - seen[k] for k in seen}
        if not any(delta.values()):
            return None, None
        for k in seen:
            seen[k] = getattr(stats, k)
        names = {**self.PILOT, **self.LOG}
        log = "Link: " + " ".join(f"{v} {names[k]}" for k, v in delta.items() if v)
        pilot = " ".join(f"{delta[k]} {n}" for k, n in self.PILOT.items() if delta[k])
        return log, ("Link: " + pilot) if pilot else None


def format_cycle(result: CycleResult, t_ns: int | None = None) -> str:
    """One console line per cycle: time, per requirement the metric y, the forecast band
    (lowest to decision-quantile max over the horizon) and the policy state; alerts appended."""
    t = (result.t_ns if t_ns is None else t_ns) / 1e9
    parts = [f"t={t:7.1f}s"]
    for m in result.metrics:
        req = m.requirement
        d = result.decision(req)
        f = result.forecast(req)
        band = (
            f"[{float(f.quantiles[:, 0].min()):+5.1f},{f.tail_max:+5.1f}]"
            if f is not None
            else "[  -- ,  -- ]"
        )
        state = d.state.value.upper() if d is not None else "?"
        y = f"{m.y:+5.1f}" if m.y == m.y else "  nan"
        parts.append(f"{req.label:3s} y={y}{req.units:3s} fc{band} {state:8s}")
    parts.append(f"health={result.health.state.value}")
    for a in result.alerts:
        parts.append(f"| {Severity(a.severity).name} {a.text!r}")
    return " ".join(parts)
