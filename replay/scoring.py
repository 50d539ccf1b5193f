"""Scoring a replay: the monitor's warnings against the actual violations in the log.

Definitions (times are log times; ``h`` = forecast horizon in seconds = horizon steps * dt):

Violation event (requirement r)
    A maximal run of consecutive ground-truth samples (every recorded position, see
    ``replay.truth``) with ``y_r = |x_r| - threshold_r >= 0``. Two runs separated by less than
    ``merge_gap_s`` of ``y_r < 0`` are one event. Its onset ``tv`` is the time of its first
    sample. A run that is already on at the first truth sample has no observable onset: it is
    counted in ``violations_at_start`` and scored neither as hit nor as miss.

Warning event (requirement r)
    A maximal run of consecutive control cycles whose policy state for r is WARNING or
    CRITICAL. Its onset ``tw`` is the first such cycle; its end ``te`` is the first later cycle
    in another state (or the last cycle of the log).

Scores
    - tp: violation events warned in time: some warning event has ``tw <= tv`` and
      ``te >= tv - h`` (active at the onset, or cleared less than one horizon before it).
      Lead time = ``tv - tw`` of the LATEST such warning onset (conservative).
    - fn: violation events not warned in time (``missed``, with their onset times). A warning
      raised after ``tv``, during the violation, does not rescue it.
    - fp: warning events after which nothing happened: no violation sample in ``[tw, te + h]``.
    - precision = tp / (tp + fp), recall = tp / (tp + fn), F3 = 10 P R / (9 P + R) (the paper's
      F-beta with beta = 3). None where the denominator is zero (e.g. no warning and no
      violation): "undefined", never a made-up 1.0.

Per-step scores (``score_steps``, the paper's rolling-horizon criterion on the raw forecaster,
before the policy): at each cycle with a forecast, predicted = max over the horizon of the
decision quantile >= 0, actual = max of ``y_r`` over truth samples in ``(t, t + h]`` >= 0;
cycles whose horizon runs past the last truth sample are not scored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Event:
    """A [start_ns, end_ns] interval of one requirement (violation or warning)."""

    requirement: str
    start_ns: int
    end_ns: int


@dataclass(frozen=True)
class EventScore:
    tp: int
    fp: int
    fn: int
    violations: int  # scored violation events (tp + fn)
    violations_at_start: int
    warnings: int
    lead_times_s: tuple[float, ...]  # one per tp, in onset order
    missed_s: tuple[float, ...]  # onset times (s since log start) of the fn
    false_warnings_s: tuple[float, ...]  # onset times of the fp

    @property
    def precision(self) -> float | None:
        return _ratio(self.tp, self.tp + self.fp)

    @property
    def recall(self) -> float | None:
        return _ratio(self.tp, self.tp + self.fn)

    @property
    def f3(self) -> float | None:
        return f_beta(self.precision, self.recall)


@dataclass(frozen=True)
class StepScore:
    tp: int
    fp: int
    fn: int
    tn: int

    @property
    def precision(self) -> float | None:
        return _ratio(self.tp, self.tp + self.fp)

    @property
    def recall(self) -> float | None:
        return _ratio(self.tp, self.tp + self.fn)

    @property
    def f3(self) -> float | None:
        return f_beta(self.precision, self.recall)

    def to_json_dict(self) -> dict:
        return {
            "tp": self.tp,
            "fp": self.fp,
            "fn": self.fn,
            "tn": self.tn,
            "precision": self.precision,
            "recall": self.recall,
            "f3": self.f3,
        }


def _ratio(a: int, b: int) -> float | None:
    return a / b if b else None


def f_beta(p: float | None, r: float | None, beta: float = 3.0) -> float | None:
    """F-beta; beta 3 gives the paper's F3 = 10PR / (9P + R). None if P or R is undefined."""
    if p is None or r is None:
        return None
    b2 = beta * beta
    den = b2 * p + r
    return (1 + b2) * p * r / den if den > 0 else 0.0


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [i, j] (inclusive) of consecutive True values."""
    if flags.size == 0:
        return []
    d = np.diff(np.r_[0, flags.astype(np.int8), 0])
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def violation_events(
    requirement: str, t_ns: np.ndarray, y: np.ndarray, merge_gap_s: float = 1.0
) -> tuple[list[Event], int]:
    """(events, at_start): violation events of one requirement, and how many were already on
    at the first sample (those are not in ``events``). ``y`` NaN counts as no violation."""
    runs = _runs(np.nan_to_num(y, nan=-np.inf) >= 0.0)
    merged: list[list[int]] = []
    gap_ns = int(merge_gap_s * 1e9)
    for i, j in runs:
        if merged and t_ns[i] - t_ns[merged[-1][1]] < gap_ns:
            merged[-1][1] = j
        else:
            merged.append([i, j])
    at_start = 1 if merged and merged[0][0] == 0 else 0
    events = [Event(requirement, int(t_ns[i]), int(t_ns[j])) for i, j in merged[at_start:]]
    return events, at_start


def warning_events(requirement: str, t_ns: np.ndarray, warned: np.ndarray) -> list[Event]:
    """Warning events from per-cycle flags (policy state WARNING or CRITICAL)."""
    out = []
    n = len(t_ns)
    for i, j in _runs(np.asarray(warned, bool)):
        end = t_ns[j + 1] if j + 1 < n else t_ns[j]
        out.append(Event(requirement, int(t_ns[i]), int(end)))
    return out


def score_events(
    violations: list[Event],
    at_start: int,
    warnings: list[Event],
    truth_t_ns: np.ndarray,
    truth_y: np.ndarray,
    horizon_s: float,
    t0_ns: int,
) -> EventScore:
    """Score one requirement (definitions in the module docstring)."""
    h = int(horizon_s * 1e9)
    lead, missed = [], []
    for v in violations:
        onsets = [
            w.start_ns for w in warnings if w.start_ns <= v.start_ns and w.end_ns >= v.start_ns - h
        ]
        if onsets:
            lead.append((v.start_ns - max(onsets)) / 1e9)
        else:
            missed.append((v.start_ns - t0_ns) / 1e9)
    viol_t = truth_t_ns[np.nan_to_num(truth_y, nan=-np.inf) >= 0.0]
    false = []
    for w in warnings:
        lo = np.searchsorted(viol_t, w.start_ns, "left")
        hi = np.searchsorted(viol_t, w.end_ns + h, "right")
        if hi <= lo:
            false.append((w.start_ns - t0_ns) / 1e9)
    return EventScore(
        tp=len(lead),
        fp=len(false),
        fn=len(missed),
        violations=len(violations),
        violations_at_start=at_start,
        warnings=len(warnings),
        lead_times_s=tuple(lead),
        missed_s=tuple(missed),
        false_warnings_s=tuple(false),
    )


def score_steps(
    cycle_t_ns: np.ndarray,
    tail_max: np.ndarray,
    truth_t_ns: np.ndarray,
    truth_y: np.ndarray,
    horizon_s: float,
) -> StepScore:
    """Per-step scores of the raw forecaster (module docstring). ``tail_max`` NaN = no forecast."""
    tp = fp = fn = tn = 0
    if truth_t_ns.size == 0:
        return StepScore(0, 0, 0, 0)
    h = int(horizon_s * 1e9)
    last = truth_t_ns[-1]
    y = np.nan_to_num(truth_y, nan=-np.inf)
    for t, m in zip(cycle_t_ns.tolist(), tail_max.tolist(), strict=True):
        if m != m or t + h > last:  # NaN: no forecast this cycle
            continue
        lo = np.searchsorted(truth_t_ns, t, "right")
        hi = np.searchsorted(truth_t_ns, t + h, "right")
        if hi <= lo:
            continue
        actual = bool(y[lo:hi].max() >= 0.0)
        pred = m >= 0.0
        if pred and actual:
            tp += 1
        elif pred:
            fp += 1
        elif actual:
            fn += 1
        else:
            tn += 1
    return StepScore(tp, fp, fn, tn)
