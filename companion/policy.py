"""Alert policy of one requirement: forecasts in, alerts and action requests out.

A violation is predicted when the maximum over the horizon of the q-quantile is >= 0 (the
Forecast says so). Then, per requirement:

- debounce: ``debounce_cycles`` consecutive predicted cycles before the WARNING (one noisy
  forecast is not an alarm); with ``debounce_holds_action`` False it holds back the WARNING
  only: a cycle whose escalation rule (below, as if warned in that cycle) says the action is
  due escalates at once, so the action comes exactly when it would without a debounce, and
  the debounce removes only warnings that no action follows within it;
- WARNING text says what, when and how sure: ``"CTE breach in 2s q99.5 +0.8m"``;
- escalation to CRITICAL with an ActionRequest when the prediction persists
  ``escalate_after_s`` seconds after the warning, when the breach is predicted within
  ``escalate_within_s``, or when the requirement is actually violated while warned; once per
  warning (the action is not re-requested every cycle);
- the intervention is stricter than the warning: with ``intervene_quantile`` > 0, a
  "persists"/"imminent" escalation also needs that lower quantile (e.g. the median) to predict
  the breach soon enough for the vehicle's stop: its interpolated breach time within the time
  the vehicle needs (``stop_needed_s``, companion/stopping.py: latency + the stop's equivalent
  time at the current speed + one control period), or, without a stopping model, within
  ``intervene_within_s`` when > 0 (the old constant rule), for ``intervene_cycles``
  consecutive warned cycles (the q=0.995 warning stays early and sensitive; the action waits
  for agreement). That quantile's path carries the decision quantile's online-adaptation
  offsets (companion/adaptation.py), so a world that runs above the model moves both; with
  ``intervene_margin`` > 0 also the current |metric| within that margin of the threshold
  (requirement units). An actual violation escalates regardless;
- hysteresis: INFO "clear" only after ``hysteresis_cycles`` consecutive non-predicted cycles;
- cooldown: at most one WARNING per ``cooldown_s`` (a suppressed warning also suppresses its
  "clear", so the operator never sees an unpaired message). CRITICAL is never suppressed.

Cycles without a forecast (no run, warming up, unhealthy) neither confirm nor clear a warning;
they reset the debounce count. The end of a taxi run clears an active warning with an INFO.
"""

from __future__ import annotations

import numpy as np

from companion.config import PolicyConfig
from companion.decisions import (
    ActionRequest,
    Alert,
    AlertKind,
    Forecast,
    Metric,
    NoForecastReason,
    PolicyState,
    Requirement,
    RequirementDecision,
    Severity,
)
from companion.stopping import breach_time_s


def _q_label(q: float) -> str:
    return f"q{q * 100:g}"


def _when(ttb: float | None) -> str:
    return "now" if ttb is None else f"in {ttb:g}s"


def _adaptation_offsets(f: Forecast) -> np.ndarray | float:
    """What online adaptation added to the decision quantile this cycle, per step
    (``f.tail`` minus the model's own column; 0 without adaptation). The intervention quantile
    carries the same offsets: where this world's metric runs above the model's forecasts (the
    adaptation's evidence), the stop must come earlier too. Measured in ArduPilot SITL: the
    shipped cte model's raw q0.95 covered 64 % of the realised 1 s steps, and an intervention
    gated on it came too late for the coast (docs/SITL.md)."""
    for j, lv in enumerate(f.levels):
        if abs(lv - f.q) < 1e-9:
            return f.tail - f.quantiles[:, j]
    return 0.0


def warning_text(req: Requirement, f: Forecast) -> str:
    """E.g. ``"CTE breach in 2s q99.5 +0.8m"`` (what, when, how sure)."""
    return f"{req.label} breach {_when(f.time_to_breach_s)} {_q_label(f.q)} {f.tail_max:+.1f}{req.units}"


class RequirementPolicy:
    """The state machine of one requirement (module docstring). ``act``: whether escalation
    comes with an ActionRequest (False for warn-only profiles)."""

    def __init__(self, requirement: Requirement, cfg: PolicyConfig, act: bool) -> None:
        self.req = requirement
        self.cfg = cfg
        self.act = act and cfg.escalate
        self._cooldown_ns = int(cfg.cooldown_s * 1e9)
        self._persist_ns = int(cfg.escalate_after_s * 1e9)
        self.agree_cycles = 0  # consecutive cycles the intervention quantile predicts a breach
        self.warned_since_ns: int | None = None  # when the current WARNING state began
        self.state = PolicyState.NOMINAL
        self.predicted_cycles = 0
        self.clear_cycles = 0
        self.warned_cycles = 0
        self.last_warning_ns: int | None = None
        self.suppressed = 0  # warnings swallowed by the cooldown
        self._announced = False  # the current WARNING/CRITICAL was sent to the operator
        self._needed_s: float | None = None  # this cycle's stop_needed_s
        self._y0 = 0.0  # this cycle's metric (the start of the interpolated breach path)

    def step(
        self,
        t_ns: int,
        forecast: Forecast | None,
        metric: Metric,
        reason: NoForecastReason | None,
        stop_needed_s: float | None = None,
    ) -> tuple[RequirementDecision, tuple[Alert, ...], tuple[ActionRequest, ...]]:
        """One cycle. ``forecast`` None: no forecast this cycle, for ``reason``.
        ``stop_needed_s``: how soon before the breach the action must come (None: the
        constant ``intervene_within_s`` rule)."""
        self._needed_s, self._y0 = stop_needed_s, metric.y
        alerts: tuple[Alert, ...] = ()
        actions: tuple[ActionRequest, ...] = ()
        if forecast is None:
            self.predicted_cycles = 0
            self.agree_cycles = 0
        elif forecast.predicted_violation:
            self.predicted_cycles += 1
            self.agree_cycles = self.agree_cycles + 1 if self._agrees(forecast) else 0
            self.clear_cycles = 0
            if self.state is PolicyState.NOMINAL:
                if self.predicted_cycles >= self.cfg.debounce_cycles or self._due_now(
                    t_ns, forecast, metric
                ):
                    alerts, actions = self._warn(t_ns, forecast, metric)
            else:
                self.warned_cycles += 1
                if self.state is PolicyState.WARNING:
                    why = self._escalation_reason(t_ns, forecast, metric)
                    if why:
                        alerts, actions = self._escalate(t_ns, forecast, why)
        else:
            self.predicted_cycles = 0
            self.agree_cycles = 0
            if self.state is not PolicyState.NOMINAL:
                self.clear_cycles += 1
                if self.clear_cycles >= self.cfg.hysteresis_cycles:
                    alerts = self._clear(
                        t_ns,
                        f"{self.req.label} clear {_q_label(forecast.q)} {forecast.tail_max:+.1f}{self.req.units}",
                    )
        state = self.state
        if forecast is None and state is PolicyState.NOMINAL:
            state = PolicyState.IDLE
        decision = RequirementDecision(
            self.req, state, self.predicted_cycles, self.clear_cycles, reason
        )
        return decision, alerts, actions

    def end_episode(self, t_ns: int) -> tuple[Alert, ...]:
        """The taxi run ended: clear an active warning (INFO) and reset the counters."""
        self.predicted_cycles = 0
        if self.state is PolicyState.NOMINAL:
            return ()
        return self._clear(t_ns, f"{self.req.label} clear: run ended")

    # -- transitions ------------------------------------------------------------------------------
    def _agrees(self, f: Forecast) -> bool:
        """The intervention quantile also predicts the breach (True when the gate is off)."""
        q = self.cfg.intervene_quantile
        if q <= 0.0:
            return True
        for i, lv in enumerate(f.levels):
            if abs(lv - q) < 1e-9:
                path = f.quantiles[:, i] + _adaptation_offsets(f)
                hit = np.flatnonzero(path >= 0.0)
                if hit.size == 0:
                    return False
                if self._needed_s is not None:  # the vehicle's stop decides
                    t_b = breach_time_s(path, f.dt_s, self._y0)
                    return t_b is not None and t_b <= self._needed_s + 1e-9
                within = self.cfg.intervene_within_s
                return within <= 0.0 or (hit[0] + 1) * f.dt_s <= within + 1e-9
        return f.predicted_violation  # level not produced (refused at start-up by check_spec)

    def _due_now(self, t_ns: int, f: Forecast, m: Metric) -> bool:
        """Still debouncing, but the action must not wait for it (``debounce_holds_action``
        False): would a WARNING issued now escalate at once?"""
        if self.cfg.debounce_holds_action or not self.act:
            return False
        return self._escalation_reason(t_ns, f, m, warned_since_ns=t_ns) is not None

    def _escalation_reason(
        self, t_ns: int, f: Forecast, m: Metric, warned_since_ns: int | None = None
    ) -> str | None:
        """Why the warning escalates now (None: it does not). ``warned_since_ns``: when the
        warning began, if not the current one's (a warning not yet issued)."""
        c = self.cfg
        since = self.warned_since_ns if warned_since_ns is None else warned_since_ns
        if not c.escalate:
            return None
        if c.escalate_on_violation and m.y >= 0.0:
            return "violated"
        if self.agree_cycles < c.intervene_cycles:
            return None
        if c.intervene_margin > 0.0 and not m.y >= -c.intervene_margin:  # NaN: not near
            return None
        if f.time_to_breach_s is not None and f.time_to_breach_s <= c.escalate_within_s:
            return "imminent"
        if since is not None and t_ns - since >= self._persist_ns:
            return "persists"
        return None

    def _warn(self, t_ns: int, f: Forecast, m: Metric):
        self.state = PolicyState.WARNING
        self.warned_cycles = 0
        self.warned_since_ns = t_ns
        self.clear_cycles = 0
        why = self._escalation_reason(t_ns, f, m)
        if why:  # imminent already: one CRITICAL instead of a WARNING then a CRITICAL
            return self._escalate(t_ns, f, why)
        if self.last_warning_ns is not None and t_ns - self.last_warning_ns < self._cooldown_ns:
            self.suppressed += 1
            self._announced = False
            return (), ()
        self.last_warning_ns = t_ns
        self._announced = True
        alert = Alert(
            t_ns,
            Severity.WARNING,
            self.req,
            warning_text(self.req, f),
            AlertKind.PREDICTED_VIOLATION,
        )
        return (alert,), ()

    def _escalate(self, t_ns: int, f: Forecast, why: str):
        self.state = PolicyState.CRITICAL
        self._announced = True
        self.last_warning_ns = t_ns
        text = f"{self.req.label} CRIT {_when(f.time_to_breach_s)} {_q_label(f.q)} {f.tail_max:+.1f}{self.req.units} {why}"
        alert = Alert(t_ns, Severity.CRITICAL, self.req, text, AlertKind.ESCALATION)
        actions = (ActionRequest(t_ns, self.req, f"{why}: {text}"),) if self.act else ()
        return (alert,), actions

    def _clear(self, t_ns: int, text: str) -> tuple[Alert, ...]:
        announced = self._announced
        self.state = PolicyState.NOMINAL
        self.clear_cycles = 0
        self.warned_cycles = 0
        self.warned_since_ns = None
        self._announced = False
        if not announced:
            return ()
        return (Alert(t_ns, Severity.INFO, self.req, text, AlertKind.CLEAR),)
