"""Event-level alarm metrics: warnings as a pilot sees them (issue 12, section 4).

One definition for every place that reports alarms (``companion evaluate``, replay reports,
the closed-loop bench, the SITL campaign). Window-level F3 (models/metrics.py) stays for the
study; these count *warnings*, not windows. Pure Python and NumPy; times in seconds.

Inputs, per taxi run (or per scored segment of one), a :class:`Timeline`:

- ``duration_s``: how long it was observed (taxiing);
- ``warnings[r]``: the warning intervals ``(start_s, end_s)`` of requirement r: from the first
  cycle in WARNING or CRITICAL to the first later cycle in another state (or the end of the run);
- ``violations[r]``: the intervals during which r was actually violated (|x| >= threshold).

Definitions, per requirement r, over a set of timelines:

- nominal run: no violation of *any* requirement in it; its duration counts as nominal hours.
- a warning is *followed by a violation* when a violation of r overlaps ``[start, end + h]``
  (h = r's forecast horizon, s): some cycle of the warning claimed "a violation within h" and
  one came (or was already happening). The others are false warnings.
- ``warnings_per_nominal_hour``: warnings of r in nominal runs (all false by construction) per
  nominal hour, with an exact (Garwood) Poisson 95 % interval. ``false_warnings_per_hour``:
  warnings not followed by a violation, over all runs, per hour of all runs.
- ``share_followed``: warnings followed by a violation / warnings (None without warnings).
- ``median_warning_duration_s``: median of ``end - start`` over all warnings of r.
- a violation onset (the start of a violation interval after the run's start) is *warned*
  when a warning of r began at or before it and had not ended more than h before it (active
  at the onset, or cleared less than one horizon earlier); ``median_lead_time_s`` is the onset
  minus the latest such warning start. This is replay/scoring.py's event criterion.

    from models.alarm_events import Timeline, alarm_event_metrics, intervals
    tl = Timeline(duration_s, {"cte": intervals(t_s, warned)}, {"cte": intervals(t_s, y >= 0)})
    metrics = alarm_event_metrics([tl, ...], {"cte": 5.0, "he": 3.0})   # {req: AlarmEvents}
    metrics["cte"].to_json()
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

Interval = tuple[float, float]


@dataclass(frozen=True)
class Timeline:
    """One run: its observed duration (s), and per requirement name its warning and violation
    intervals ``(start_s, end_s)``, each list in time order. A requirement missing from
    ``violations`` was never violated; missing from ``warnings``, never warned."""

    duration_s: float
    warnings: Mapping[str, Sequence[Interval]] = field(default_factory=dict)
    violations: Mapping[str, Sequence[Interval]] = field(default_factory=dict)

    @property
    def nominal(self) -> bool:
        """No violation of any requirement."""
        return not any(len(v) for v in self.violations.values())


def intervals(t_s, flags, end_s: float | None = None) -> list[Interval]:
    """Maximal runs of True in per-sample ``flags`` at times ``t_s`` (s, increasing) as
    ``(start, end)``: start = the first flagged sample, end = the next sample's time, or
    ``end_s`` (default: the last sample's time) when the run lasts to the end."""
    t = np.asarray(t_s, dtype=np.float64)
    f = np.asarray(flags, dtype=bool)
    if f.shape != t.shape:
        raise ValueError(f"intervals: flags shape {f.shape} != t_s shape {t.shape}")
    if f.size == 0:
        return []
    d = np.diff(np.r_[0, f.astype(np.int8), 0])
    starts = np.flatnonzero(d == 1)
    stops = np.flatnonzero(d == -1)  # first index after the run
    last = float(t[-1]) if end_s is None else float(end_s)
    return [
        (float(t[i]), float(t[j]) if j < len(t) else last)
        for i, j in zip(starts.tolist(), stops.tolist(), strict=True)
    ]


def poisson_rate_ci95(events: int, hours: float) -> list[float] | None:
    """Exact (Garwood) 95 % interval [lo, hi] for a Poisson rate, events per hour, from
    ``events`` counted over ``hours`` of exposure (None when hours <= 0). 0 events in 1 h:
    [0, 3.689]."""
    if hours <= 0:
        return None
    # chi2.ppf(p, 2k) / 2 == gammaincinv(k, p); scipy.special imports far faster than stats
    from scipy.special import gammaincinv

    lo = 0.0 if events == 0 else gammaincinv(events, 0.025)
    hi = gammaincinv(events + 1, 0.975)
    return [round(float(lo) / hours, 3), round(float(hi) / hours, 3)]


@dataclass(frozen=True)
class AlarmEvents:
    """Event-level metrics of one requirement (module docstring for the definitions)."""

    requirement: str
    horizon_s: float
    runs: int
    nominal_runs: int
    hours: float
    nominal_hours: float
    warnings: int
    warnings_followed: int
    nominal_warnings: int
    violations: int
    violations_warned: int
    warning_durations_s: tuple[float, ...]
    lead_times_s: tuple[float, ...]

    @property
    def false_warnings(self) -> int:
        return self.warnings - self.warnings_followed

    @property
    def share_followed(self) -> float | None:
        return self.warnings_followed / self.warnings if self.warnings else None

    @property
    def warnings_per_nominal_hour(self) -> float | None:
        return self.nominal_warnings / self.nominal_hours if self.nominal_hours > 0 else None

    @property
    def false_warnings_per_hour(self) -> float | None:
        return self.false_warnings / self.hours if self.hours > 0 else None

    @property
    def median_warning_duration_s(self) -> float | None:
        d = self.warning_durations_s
        return float(statistics.median(d)) if d else None

    @property
    def share_violations_warned(self) -> float | None:
        return self.violations_warned / self.violations if self.violations else None

    def to_json(self) -> dict:
        def r(x, nd=3):
            return None if x is None else round(float(x), nd)

        lead = self.lead_times_s
        return {
            "horizon_s": self.horizon_s,
            "runs": self.runs,
            "hours": r(self.hours, 4),
            "nominal_runs": self.nominal_runs,
            "nominal_hours": r(self.nominal_hours, 4),
            "warnings": self.warnings,
            "warnings_followed_by_violation": self.warnings_followed,
            "share_followed_by_violation": r(self.share_followed),
            "false_warnings": self.false_warnings,
            "false_warnings_per_hour": r(self.false_warnings_per_hour, 2),
            "false_warnings_per_hour_ci95": poisson_rate_ci95(self.false_warnings, self.hours),
            "nominal_warnings": self.nominal_warnings,
            "warnings_per_nominal_hour": r(self.warnings_per_nominal_hour, 2),
            "warnings_per_nominal_hour_ci95": poisson_rate_ci95(
                self.nominal_warnings, self.nominal_hours
            ),
            "median_warning_duration_s": r(self.median_warning_duration_s, 2),
            "violations": self.violations,
            "violations_warned": self.violations_warned,
            "share_violations_warned": r(self.share_violations_warned),
            "median_lead_time_s": r(statistics.median(lead), 2) if lead else None,
        }


def _overlaps(viol: Sequence[Interval], lo: float, hi: float) -> bool:
    return any(a <= hi and b >= lo for a, b in viol)


def _score(tl: Timeline, req: str, h: float):
    """(warnings, followed, durations, onsets, warned onsets, lead times) of one timeline."""
    warns = list(tl.warnings.get(req, ()))
    viol = list(tl.violations.get(req, ()))
    followed = sum(_overlaps(viol, s, e + h) for s, e in warns)
    durations = [e - s for s, e in warns]
    onsets = [a for a, _b in viol if a > 0.0]  # on from the start: no observable onset
    leads = []
    for tv in onsets:
        starts = [s for s, e in warns if s <= tv and e >= tv - h]
        if starts:
            leads.append(tv - max(starts))
    return len(warns), followed, durations, len(onsets), leads


def alarm_event_metrics(
    timelines: Sequence[Timeline], horizon_s: Mapping[str, float] | float
) -> dict[str, AlarmEvents]:
    """Event-level metrics per requirement over ``timelines``. ``horizon_s``: the forecast
    horizon (s) per requirement name, or one value for all; the requirements scored are its
    keys (with one value: every name found in the timelines)."""
    if isinstance(horizon_s, Mapping):
        horizons = {str(k): float(v) for k, v in horizon_s.items()}
    else:
        names = sorted({r for tl in timelines for r in (*tl.warnings, *tl.violations)})
        horizons = dict.fromkeys(names, float(horizon_s))
    for r, h in horizons.items():
        if not (math.isfinite(h) and h >= 0):
            raise ValueError(f"horizon_s[{r!r}]: expected a finite number >= 0, found {h!r}")
    out = {}
    hours = sum(tl.duration_s for tl in timelines) / 3600.0
    nominal = [tl for tl in timelines if tl.nominal]
    nominal_hours = sum(tl.duration_s for tl in nominal) / 3600.0
    for req, h in horizons.items():
        n_w = n_f = n_nom = n_v = 0
        durations: list[float] = []
        leads: list[float] = []
        for tl in timelines:
            w, f, d, v, lead = _score(tl, req, h)
            n_w, n_f, n_v = n_w + w, n_f + f, n_v + v
            n_nom += w if tl.nominal else 0
            durations.extend(d)
            leads.extend(lead)
        out[req] = AlarmEvents(
            requirement=req,
            horizon_s=h,
            runs=len(timelines),
            nominal_runs=len(nominal),
            hours=hours,
            nominal_hours=nominal_hours,
            warnings=n_w,
            warnings_followed=n_f,
            nominal_warnings=n_nom,
            violations=n_v,
            violations_warned=len(leads),
            warning_durations_s=tuple(durations),
            lead_times_s=tuple(leads),
        )
    return out
