"""Replay reports: per-file and aggregate ``summary.json``, the effective config, scoring.

Scoring definitions are in :mod:`replay.scoring`. All times in a summary are seconds since the
first sample of the log (``*_s``); ``lead_times_s`` lists one lead time per warned violation.
``precision``/``recall``/``f3`` are null where undefined (no warning, no violation).
``requirements.<r>.events`` (and ``events`` of the aggregate) are the event-level alarm metrics
of models/alarm_events.py (warnings per nominal taxi hour, share followed by a violation,
median warning duration) over ``timeline``: taxiing time, warning and violation intervals.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from companion.config import MonitorConfig, to_dict, to_yaml
from companion.decisions import PolicyState, Requirement
from models.alarm_events import Timeline, alarm_event_metrics, intervals
from models.api import Forecaster
from replay.driver import ReplayRun
from replay.scoring import (
    EventScore,
    StepScore,
    f_beta,
    score_events,
    score_steps,
    violation_events,
    warning_events,
)

WARNED_STATES = (PolicyState.WARNING, PolicyState.CRITICAL)
# Fields that depend on the machine, not on the inputs (left out when comparing two replays).
TIMING_KEYS = ("wall_s", "realtime_factor")


def horizon_s(forecaster: Forecaster) -> float:
    spec = forecaster.spec
    return spec.horizon * spec.dt_s


def requirement_series(run: ReplayRun, req: Requirement) -> dict[str, np.ndarray]:
    """Per-cycle arrays of one requirement: t_ns, warned flag, tail_max (NaN: no forecast)."""
    t, warned, tail = [], [], []
    for c in run.cycles:
        d = c.decision(req)
        if d is None:
            continue
        f = c.forecast(req)
        t.append(c.t_ns)
        warned.append(d.state in WARNED_STATES)
        tail.append(f.tail_max if f is not None else math.nan)
    return {
        "t_ns": np.asarray(t, dtype=np.int64),
        "warned": np.asarray(warned, dtype=bool),
        "tail_max": np.asarray(tail, dtype=float),
    }


def score_requirement(
    run: ReplayRun, req: Requirement, threshold: float, h_s: float, merge_gap_s: float = 1.0
) -> tuple[EventScore, StepScore]:
    truth = run.truth
    y = truth.y(req.value, threshold)
    viol, at_start = violation_events(req.value, truth.t_ns, y, merge_gap_s)
    ser = requirement_series(run, req)
    warns = warning_events(req.value, ser["t_ns"], ser["warned"])
    t0 = run.first_t_ns or 0
    ev = score_events(viol, at_start, warns, truth.t_ns, y, h_s, t0)
    st = score_steps(ser["t_ns"], ser["tail_max"], truth.t_ns, y, h_s)
    return ev, st


def timeline(run: ReplayRun, config: MonitorConfig) -> Timeline:
    """The run as models.alarm_events sees it (s since the first sample): taxiing time (cycles
    with an active taxi run), warning events of the enabled requirements, violations of both
    requirements from the logged positions."""
    t0 = run.first_t_ns or 0
    ct = np.asarray([c.t_ns for c in run.cycles], dtype=np.int64)
    active = [c.episode.active for c in run.cycles]
    taxi_s = sum(e - s for s, e in intervals((ct - t0) / 1e9, active))
    warns = {}
    for req in config.enabled_requirements:
        ser = requirement_series(run, req)
        warns[req.value] = [
            ((w.start_ns - t0) / 1e9, (w.end_ns - t0) / 1e9)
            for w in warning_events(req.value, ser["t_ns"], ser["warned"])
        ]
    tt = (run.truth.t_ns - t0) / 1e9
    viol = {
        r.value: intervals(tt, run.truth.y(r.value, config.requirement(r).threshold) >= 0.0)
        for r in Requirement
    }
    return Timeline(taxi_s, warns, viol)


def _timeline_json(tl: Timeline) -> dict:
    return {"duration_s": tl.duration_s, "warnings": tl.warnings, "violations": tl.violations}


def _events(timelines: Sequence[Timeline], horizons: dict[str, float]) -> dict[str, dict]:
    return {r: m.to_json() for r, m in alarm_event_metrics(timelines, horizons).items()}


def summarize(
    run: ReplayRun,
    config: MonitorConfig,
    forecasters: Mapping[Requirement, Forecaster],
) -> dict:
    """The per-file summary (see module docstring for units)."""
    per: dict[str, dict] = {}
    tot = {"tp": 0, "fp": 0, "fn": 0, "warnings": 0, "violations": 0}
    lead: list[float] = []
    missed: list[dict] = []
    false: list[dict] = []
    horizons: dict[str, float] = {}
    for req in config.enabled_requirements:
        if req not in forecasters:
            continue
        h_s = horizon_s(forecasters[req])
        thr = config.requirement(req).threshold
        ev, st = score_requirement(run, req, thr, h_s)
        per[req.value] = {
            "threshold": thr,
            "units": req.units,
            "horizon_s": h_s,
            "model": forecasters[req].spec.kind,
            "quantile": config.policy_for(req).quantile,
            "warnings": ev.warnings,
            "violations": ev.violations,
            "violations_at_start": ev.violations_at_start,
            "tp": ev.tp,
            "fp": ev.fp,
            "fn": ev.fn,
            "precision": ev.precision,
            "recall": ev.recall,
            "f3": ev.f3,
            "lead_times_s": list(ev.lead_times_s),
            "missed_s": list(ev.missed_s),
            "false_warnings_s": list(ev.false_warnings_s),
            "per_step": st.to_json_dict(),
        }
        for k in tot:
            tot[k] += getattr(ev, k)
        horizons[req.value] = h_s
        lead += ev.lead_times_s
        missed += [{"requirement": req.value, "t_s": t} for t in ev.missed_s]
        false += [{"requirement": req.value, "t_s": t} for t in ev.false_warnings_s]
    alerts: dict[str, int] = {}
    actions = 0
    for c in run.cycles:
        for a in c.alerts:
            alerts[a.kind.value] = alerts.get(a.kind.value, 0) + 1
        actions += len(c.actions)
    p = tot["tp"] / (tot["tp"] + tot["fp"]) if tot["tp"] + tot["fp"] else None
    r = tot["tp"] / (tot["tp"] + tot["fn"]) if tot["tp"] + tot["fn"] else None
    tl = timeline(run, config)
    for name, ev_json in _events([tl], horizons).items():
        per[name]["events"] = ev_json  # event-level alarm metrics (models/alarm_events.py)
    return {
        "source": run.path,
        "kind": run.kind,
        "ticks": len(run.cycles),
        "forecast_cycles": sum(1 for c in run.cycles if c.forecasts),
        "warnings": tot["warnings"],
        "violations": tot["violations"],
        "tp": tot["tp"],
        "fp": tot["fp"],
        "fn": tot["fn"],
        "precision": p,
        "recall": r,
        "f3": f_beta(p, r),
        "lead_times_s": lead,
        "missed": missed,
        "false_warnings": false,
        "quantile": config.policy.quantile,
        "requirements": per,
        "timeline": _timeline_json(tl),
        "alerts": alerts,
        "actions": actions,
        "bad_packets": run.stats.bad_packets,
        "source_stats": run.stats.to_json_dict(),
        "log_duration_s": run.log_duration_s,
        "wall_s": run.wall_s,
        "realtime_factor": run.realtime_factor,
        "config": to_dict(config),
    }


def aggregate(summaries: Sequence[dict], config: MonitorConfig) -> dict:
    """One summary over several files: counts summed, ratios recomputed from the sums."""
    keys = ("ticks", "forecast_cycles", "warnings", "violations", "tp", "fp", "fn", "actions")
    out: dict = {"source": [s["source"] for s in summaries], "kind": "aggregate"}
    for k in keys:
        out[k] = sum(s[k] for s in summaries)
    tp, fp, fn = out["tp"], out["fp"], out["fn"]
    out["precision"] = tp / (tp + fp) if tp + fp else None
    out["recall"] = tp / (tp + fn) if tp + fn else None
    out["f3"] = f_beta(out["precision"], out["recall"])
    out["lead_times_s"] = [t for s in summaries for t in s["lead_times_s"]]
    out["missed"] = [dict(m, source=s["source"]) for s in summaries for m in s["missed"]]
    out["quantile"] = config.policy.quantile
    horizons = {r: d["horizon_s"] for s in summaries for r, d in s["requirements"].items()}
    tls = [Timeline(**s["timeline"]) for s in summaries]
    out["events"] = _events(tls, horizons)
    out["bad_packets"] = sum(s["bad_packets"] for s in summaries)
    out["log_duration_s"] = sum(s["log_duration_s"] for s in summaries)
    out["wall_s"] = sum(s["wall_s"] for s in summaries)
    out["realtime_factor"] = out["log_duration_s"] / out["wall_s"] if out["wall_s"] > 0 else None
    out["files"] = len(summaries)
    out["config"] = to_dict(config)
    return out


def json_ready(x):
    """``x`` with NaN/inf floats as None (JSON has neither), tuples as lists."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: json_ready(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_ready(v) for v in x]
    return x


def write_json(path: str | Path, obj: dict) -> None:
    Path(path).write_text(json.dumps(json_ready(obj), indent=2, allow_nan=False) + "\n")


def write_config(path: str | Path, config: MonitorConfig) -> None:
    """The effective config as YAML (loadable with ``companion.config.load_config``)."""
    Path(path).write_text(to_yaml(config))
