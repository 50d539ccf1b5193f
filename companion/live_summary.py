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
