"""Online adaptation of one requirement's decision threshold while the monitor runs.

Conformal quantile tracking, the "P" part of conformal PID control (Angelopoulos, Candes and
Tibshirani, "Conformal PID Control for Time Series Prediction", NeurIPS 2023). The decision
quantile's forecast for step j (1..h) gets an additive offset ``o_j`` (requirement units). When
the forecast made at t reaches t + j dt, the monitor compares its own realised metric y (the
fused ``|x| - threshold``) with the adapted forecast ``qhat_j(t) + o_j(t)``:

    miss = y(t + j dt) > qhat_j(t) + o_j(t)
    o_j <- clip(o_j + step * (miss - alpha), -bound, +bound),   alpha = 1 - q

Each update moves an offset by at most ``step`` (``step * max(alpha, 1 - alpha)``), and while
the clip does not bind the long-run miss rate of step j is within ``(bound + step) / (step T)``
of alpha after T updates, for ANY sequence of metrics (Angelopoulos et al., Prop. 1): where
the world differs from the training data the threshold follows it, and where it does not the
offsets wander around 0 (a calibrated model already misses at rate alpha). With ``step`` 0 the
tracker only measures the live coverage of the decision quantile.

Realised values come from the cycles themselves: y at t + j dt is interpolated between the two
cycles that bracket it (at most ``2 dt`` apart), so replay and the simulator see the same
updates as the live loop; a forecast whose horizon is cut by the end of a taxi run, a gap or
an invalid fused state is dropped, never guessed. State (:class:`TrackerState`) is plain
numbers: it goes into the cycle log, survives a restart (companion/adaptation_store.py) and
can be reset.

Per cycle: one append and at most h updates, a few microseconds.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class TrackerState:
    """The adaptation state of one requirement (requirement units; counts since reset).

    ``offsets``: the current per-step offsets (h,); ``updates`` / ``misses``: realised steps
    scored and how many exceeded the adapted forecast; ``coverage``: 1 - misses / updates (NaN
    before the first); ``target``: the decision quantile q; ``saturated``: an offset is at its
    bound (the world differs from the training data more than adaptation may absorb).
    """

    q: float
    step: float
    bound: float
    offsets: tuple[float, ...]
    updates: int
    misses: int

    @property
    def coverage(self) -> float:
        return 1.0 - self.misses / self.updates if self.updates else math.nan

    @property
    def saturated(self) -> bool:
        return self.bound > 0 and any(abs(o) >= self.bound - 1e-12 for o in self.offsets)

    def to_json(self) -> dict:
        return {
            "q": self.q,
            "step": self.step,
            "bound": self.bound,
            "offsets": [round(o, 6) for o in self.offsets],
            "updates": self.updates,
            "misses": self.misses,
            "coverage": None if not self.updates else round(self.coverage, 6),
            "saturated": self.saturated,
        }


class QuantileTracker:
    """Conformal quantile tracking of one requirement's decision quantile (module docstring).

    ``h`` steps of ``dt_s`` seconds, target level ``q``; ``step`` (0: measure only) and
    ``bound`` in requirement units."""

    def __init__(self, h: int, dt_s: float, q: float, step: float, bound: float) -> None:
        if not (h >= 1 and dt_s > 0 and 0 < q < 1 and step >= 0 and bound >= 0):
            raise ValueError(
                f"QuantileTracker: bad h={h} dt={dt_s} q={q} step={step} bound={bound}"
            )
        self.h, self.q, self.step, self.bound = h, q, step, bound
        self.alpha = 1.0 - q
        self._dt_ns = int(round(dt_s * 1e9))
        self._gap_ns = 2 * self._dt_ns
        self.offsets = np.zeros(h)
        self.updates = 0
        self.misses = 0
        # pending forecasts: [t_ns, adapted tail (h,), next step index j (0-based)]
        self._pending: deque[list] = deque()
        self._last: tuple[int, float] | None = None  # previous observation (t_ns, y)

    @property
    def saturated(self) -> bool:
        """An offset is at its bound (cheap: read by the core's health check every cycle)."""
        return self.step > 0 and bool(np.abs(self.offsets).max() >= self.bound - 1e-12)

    def state(self) -> TrackerState:
        return TrackerState(
            self.q,
            self.step,
            self.bound,
            tuple(float(o) for o in self.offsets),
            self.updates,
            self.misses,
        )

    def restore(self, s: TrackerState) -> None:
        """Continue from ``s`` (a persisted state of the same q and h). ValueError otherwise."""
        if len(s.offsets) != self.h or abs(s.q - self.q) > 1e-12:
            raise ValueError(
                f"adaptation state for q={s.q}, h={len(s.offsets)}; this model: q={self.q}, "
                f"h={self.h}"
            )
        self.offsets = np.clip(np.asarray(s.offsets, np.float64), -self.bound, self.bound)
        self.updates, self.misses = int(s.updates), int(s.misses)
        self.break_run()

    def reset(self) -> None:
        """Forget everything learnt (offsets 0, counts 0)."""
        self.offsets = np.zeros(self.h)
        self.updates = self.misses = 0
        self.break_run()

    def break_run(self) -> None:
        """The series is interrupted (taxi run ended, no valid metric): drop what is pending."""
        self._pending.clear()
        self._last = None

    def adapt(self, tail: np.ndarray) -> np.ndarray:
        """The decision quantile's forecast (h,) with the current offsets added."""
        return tail + self.offsets

    def issued(self, t_ns: int, adapted_tail: np.ndarray) -> None:
        """Remember the adapted forecast made at ``t_ns`` to score it as its steps elapse."""
        self._pending.append([t_ns, np.array(adapted_tail, dtype=np.float64), 0])

    def observe(self, t_ns: int, y: float) -> None:
        """The realised metric ``y`` at cycle time ``t_ns`` (non-decreasing): score every
        pending step whose time lies in (previous observation, t_ns]."""
        last = self._last
        if not math.isfinite(y):
            self.break_run()
            return
        self._last = (t_ns, y)
        if last is None:
            return
        t0, y0 = last
        span = t_ns - t0
        if span <= 0:
            return
        if span > self._gap_ns:  # a gap: the bracket would be a guess
            self._pending.clear()
            return
        dt = self._dt_ns
        for p in self._pending:
            while p[2] < self.h:
                target = p[0] + (p[2] + 1) * dt
                if target > t_ns:
                    break
                if target >= t0:
                    y_t = y0 + (y - y0) * (target - t0) / span
                    self._update(p[2], bool(y_t > p[1][p[2]]))
                p[2] += 1
        while self._pending and self._pending[0][2] >= self.h:
            self._pending.popleft()

    def _update(self, j: int, miss: bool) -> None:
        self.updates += 1
        if miss:
            self.misses += 1
        if self.step > 0:
            o = float(self.offsets[j]) + self.step * ((1.0 if miss else 0.0) - self.alpha)
            self.offsets[j] = min(self.bound, max(-self.bound, o))
