"""Which stop gates could meet the false-intervention budget? An exact counterfactual loop over
the dataset's world, large enough to resolve 0.5 false interventions per hour.

    python -m bench.gate_frontier --json [--scenarios 2000] [--seed 20001] [--train-seed 20000]

Why: the closed-loop bench (bench/closed_loop.py) sees about 4.7 nominal taxi hours per draw of
425 scenarios in 40 minutes, too few to tell 0.5 from 1 false intervention per hour, or a
better gate from a luckier draw. This bench asks the same question of many gates at once, on
the world the forecasters were trained in: ``sim.world.TaxiWorld``, vectorised, each vehicle's
randomness drawn from (seed, scenario index) alone (sim/perception.py NoiseSource), so a
re-simulation with an action differs from the free run by the action only.

1. Free run of every scenario (the closed-loop bench's draw: start |cte| and |he| within
   ``--start-limit``), sampled every 1 / ``MAX_CADENCE_HZ`` s.
2. A gate looks at each decision tick (every 1 / cadence s, from ``--min-forecastable`` s, up to
   the run's first cte violation) and fires at the first tick it says so.
3. The pilot takes over (MANUAL, the plane profile's default action) ``PILOT_REACTION_S`` later
   and steers on the true state; the world is re-simulated from the start with that handover.

Scored as the closed-loop bench scores (same definitions): a preventable violation is a free
run's first cte violation at or after ``--min-forecastable`` s; prevented when the re-simulated
run never reaches |cte| 5 m; a false intervention is a gate firing in a nominal run (no cte or
he violation in the free run), per nominal taxi hour. Here a run fires at most once (the
closed-loop bench counts every request of its warnings-only arm; there the two counts
differed by 0-2 per draw). ``fi_max_abs_cte_m`` lists how close each falsely stopped run came.

Gates:

- ``forecaster``: the stop gate of companion/policy.py (``RequirementPolicy._agrees``) on the
  shipped cte model: the ``quantile`` path's interpolated breach time (companion/stopping.py
  ``breach_time_s``) within ``needed_s`` = latency + the pilot's equivalent time + one decision
  period + ``margin_s`` (stopping.MEASURED, plane MANUAL). The WARNING's debounce does not hold
  the action back in the shipped config, so this is when the action comes. ``cadence_hz`` 4:
  the same gate decided four times a second (control.mode fixed-rate) on windows whose newest
  point is the tick, as companion/windows.py builds them.
- ``classifier``: gradient-boosted trees (scikit-learn) trained on ``--train-seed``'s free runs
  to give P(|cte| >= 5 m within ``--label-horizon`` s) from the 1 Hz observables (|cte|, its
  last three 1 s changes, the heading and the estimator's cte and he errors over the last
  seconds, all toward the nearer edge, the speed); fires when the probability reaches ``p``.
  ``knows: history`` adds the errors averaged over the last 3 s and 10 s (what a filter of the
  estimator's outputs against the fused pose could give a monitor);
  ``knows: error-parts`` adds what no monitor sees, the estimator's error split into its slow
  part, the lock's offset and the heading burst: whether knowing the error's structure helps.

Limits: the gates read the true cte and he at the ticks (the monitor reads them fused from GPS,
sigma 0.5 m), the MAVLink link is not emulated, and the pilot is this simulator's pilot: evidence
about this world only. ``lowest_fire_abs_cte_m``: the smallest |cte| at which a gate first fired
(the classifier is trained and asked from |cte| 2 m only).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from bench.closed_loop import scenarios_for, wilson_ci95
from models.alarm_events import poisson_rate_ci95

MAX_CADENCE_HZ = 4
PILOT_REACTION_S = 1.0  # harness.sim_driver.world_outcome's MANUAL: the pilot 1 s after the command
CHUNK = 128
# Recorded columns, per sample: the true state, the estimator's outputs, the speed; then, with
# error_parts, the estimator's slow cte and he errors, the lock's cte offset, the he burst.
COLS = ("cte_m", "he_deg", "cte_est_m", "he_est_deg", "speed_mps")
PARTS = ("slow_cte_m", "slow_he_deg", "lock_cte_m", "burst_he_deg")


def simulate(job) -> list[tuple[np.ndarray | None, float, float]]:
    """One chunk: (samples (T, C) or None, first |cte| >= 5 m s, first |he| >= 5 deg s) per
    scenario; the pilot takes the vehicle from ``pilot_at`` s (inf: never)."""
    from geometry import KMWH_04
    from sim.world import TaxiWorld, WorldConfig

    scenarios, indices, seed, pilot_at, record, parts = job
    cfg = WorldConfig()
    every = round(1.0 / (MAX_CADENCE_HZ * cfg.dt_s))
    w = TaxiWorld(scenarios, KMWH_04, seed, cfg, np.asarray(indices))
    pm = w.perception
    rows, alive = [], []
    first_c = np.full(w.n, np.nan)
    first_h = np.full(w.n, np.nan)
    while not w.done.all():
        if record and w.step_count % every == 0:
            cols = [w.cte_m, np.degrees(w.he_rad), w.cte_est_m, np.degrees(w.he_est_rad)]
            cols.append(w.speed_mps)
            if parts:
                slow_c, slow_h = pm.nominal_error(fast=False)
                st = pm.state
                cols += [slow_c, np.degrees(slow_h), -st.lock_offset_m, np.degrees(st.burst_rad)]
            rows.append(np.stack(cols))
            alive.append(~w.done)
        w.pilot |= (w.t_s >= np.asarray(pilot_at) - 1e-9) & ~w.done
        w.step()
        live = ~w.done
        hit = np.isnan(first_c) & (np.abs(w.cte_m) >= 5.0) & live
        first_c[hit] = w.t_s
        hit = np.isnan(first_h) & (np.abs(w.he_rad) >= math.radians(5.0)) & live
        first_h[hit] = w.t_s
    out = []
    for i in range(w.n):
        samples = None
        if record:
            m = np.stack(alive)[:, i]
            samples = np.stack(rows)[m, :, i]
        out.append((samples, float(first_c[i]), float(first_h[i])))
    return out


def run_all(scenarios, seed, pilot_at=None, record=False, parts=False, workers=2):
    """``simulate`` over all scenarios in chunks (the same chunks whatever ``workers``)."""
    n = len(scenarios)
    pa = np.full(n, np.inf) if pilot_at is None else np.asarray(pilot_at, float)
    jobs = [
        (scenarios[a : a + CHUNK], list(range(a, min(a + CHUNK, n))), seed, pa[a : a + CHUNK])
        + (record, parts)
        for a in range(0, n, CHUNK)
    ]
    if workers <= 1:
        return [r for job in jobs for r in simulate(job)]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return [r for res in pool.map(simulate, jobs) for r in res]


# -- the forecaster's stop gate ---------------------------------------------------------------
def past_real_columns(samples: np.ndarray, names) -> np.ndarray:
    """The model's past inputs (companion/windows.py's mapping) from recorded samples."""
    from models.api import DERIVED_PAST_REAL, toward_edge

    raw = {
        "cte_est_m": samples[:, 2],
        "he_est_deg": samples[:, 3],
        "cte_act_m": samples[:, 0],
        "he_act_deg": samples[:, 1],
    }
    out = []
    for name in names:
        if name in raw:
            out.append(raw[name])
        elif name in DERIVED_PAST_REAL:
            src, by = DERIVED_PAST_REAL[name]
            out.append(toward_edge(raw[src], raw[by]))
        else:
            raise ValueError(f"past input {name!r}: not recorded by this bench")
    return np.stack(out, -1)


def windows_at(samples, scenario, spec, ticks, stride: int):
    """WindowBatch of the model's inputs at sample indices ``ticks``: k points ``stride``
    samples (one model step) apart, the newest at the tick."""
    from models.api import WindowBatch

    k = spec.horizon * spec.context_multiplier
    ix = np.asarray(ticks)[:, None] - stride * np.arange(k - 1, -1, -1)[None, :]
    if ix.size and ix.min() < 0:
        raise ValueError(f"a window of {k} steps at sample {int(ix.min())}: before the run")
    y = (np.abs(samples[:, 0]) - 5.0)[ix]
    past = past_real_columns(samples, spec.schema.past_real)[ix]
    static = {
        "period": int(scenario.period),
        "cloud": int(scenario.cloud),
        "start_cte_m": scenario.start_cte_m,
        "start_he_deg": math.degrees(scenario.start_he_rad),
    }
    cat = [[static[c] for c in spec.schema.static_cat]] * len(ix)
    real = [[static[c] for c in spec.schema.static_real]] * len(ix)
    return WindowBatch(
        y.astype(np.float32),
        past.astype(np.float32),
        np.asarray(cat, np.int64).reshape(len(ix), -1),
        np.asarray(real, np.float32).reshape(len(ix), -1),
    )


def decision_ticks(samples, first_s: float, t0_s: float) -> np.ndarray:
    """Sample indices from t0 up to (excluding) the first cte violation and the run's end."""
    per_s = MAX_CADENCE_HZ
    end = len(samples) - 1 if math.isnan(first_s) else min(len(samples) - 1, int(first_s * per_s))
    return np.arange(int(math.ceil(t0_s * per_s)), max(end, 0))


def adaptation_offsets(ticks, y, tails, spec, adapt) -> np.ndarray:
    """(n, h) offsets the core's online adaptation (companion/adaptation.py QuantileTracker,
    fresh per run as in the closed-loop bench) adds at each decision sample ``ticks`` of one
    run: it observes the realised metric ``y`` there, then issues the adapted ``tails`` (n, h)
    of the tracked level, as the core does each cycle. ``adapt``: (q, step, bound)."""
    from companion.adaptation import QuantileTracker

    tracker = QuantileTracker(spec.horizon, spec.dt_s, *adapt)
    off = np.zeros((len(ticks), spec.horizon))
    for r, tick in enumerate(ticks):
        t_ns = int(round(tick / MAX_CADENCE_HZ * 1e9))
        tracker.observe(t_ns, float(y[r]))
        off[r] = tracker.offsets
        tracker.issued(t_ns, tracker.adapt(tails[r]))
    return off


def forecaster_breach(free, scenarios, forecaster, levels, t0_s: float, adapt=None):
    """Per scenario, (decision sample indices, {level: breach time s at each}) (inf: no
    breach). ``adapt`` (q, step, bound): the core's online adaptation (companion/adaptation.py
    QuantileTracker, fresh per run as in the closed-loop bench) tracks level q at 1 Hz, and its
    offsets are added to every level's path, as the policy adds them to the intervention
    quantile's (companion/policy.py ``_adaptation_offsets``); then only the 1 Hz ticks."""
    from companion.stopping import breach_time_s

    spec = forecaster.spec
    stride = round(spec.dt_s * MAX_CADENCE_HZ)
    cols = [spec.quantiles.index(q) for q in levels]
    out = []
    for (samples, first_s, _), sc in zip(free, scenarios, strict=True):
        ticks = decision_ticks(samples, first_s, t0_s)
        if adapt is not None:
            ticks = ticks[ticks % stride == 0]
        tb = {q: np.full(len(ticks), np.inf) for q in levels}
        if not ticks.size:
            out.append((ticks, tb))
            continue
        y = np.abs(samples[ticks, 0]) - 5.0
        qs = np.asarray(forecaster.predict_batch(windows_at(samples, sc, spec, ticks, stride)))
        off = np.zeros((len(ticks), spec.horizon))
        if adapt is not None:
            tails = qs[:, :, spec.quantiles.index(adapt[0])]
            off = adaptation_offsets(ticks, y, tails, spec, adapt)
        for q, j in zip(levels, cols, strict=True):
            for r in range(len(ticks)):
                t = breach_time_s(qs[r, :, j] + off[r], spec.dt_s, float(y[r]))
                tb[q][r] = np.inf if t is None else t
        out.append((ticks, tb))
    return out


# -- the classifier ---------------------------------------------------------------------------
KNOWS = ("observables", "history", "error-parts")
HISTORY_TAUS_S = (3.0, 10.0)  # the estimator's errors, exponentially averaged over these


def error_history(samples) -> np.ndarray:
    """(T, 4): the estimator's cte and he errors averaged over each of ``HISTORY_TAUS_S``,
    causally, from the 1 Hz samples (the estimator's period; held between them)."""
    every = MAX_CADENCE_HZ
    e = np.stack([samples[:, 2] - samples[:, 0], samples[:, 3] - samples[:, 1]], -1)
    out = np.empty((len(samples), 2 * len(HISTORY_TAUS_S)))
    for c, tau in enumerate(HISTORY_TAUS_S):
        a = 1.0 - math.exp(-1.0 / tau)
        acc = e[0].copy()
        for j in range(len(samples)):
            if j % every == 0:
                acc += a * (e[j] - acc)
            out[j, 2 * c : 2 * c + 2] = acc
    return out


def features(samples, j: int, knows: str = "observables", history=None) -> list[float]:
    """Classifier inputs at sample ``j`` (module doc), 1 s lags, toward the nearer edge;
    ``history``: ``error_history(samples)``, needed when ``knows`` is "history"."""
    s1 = MAX_CADENCE_HZ
    x = samples[: j + 1][::-1][::s1]  # rows j, j-1s, j-2s, ...
    cte, he, ce, hee, v = (x[:, c] for c in range(len(COLS)))
    s = float(np.sign(cte[0])) or 1.0
    f = [abs(cte[0]), *(s * (cte[:3] - cte[1:4])), *(s * he[:3])]
    f += [*(s * (ce[:4] - cte[:4])), *(s * (hee[:3] - he[:3])), float(v[0])]
    if knows == "history":
        f += [s * float(v) for v in history[j]]
    elif knows == "error-parts":
        f += [s * float(v) for v in samples[j, len(COLS) : len(COLS) + len(PARTS)]]
    return f


def feature_table(free, t0_s: float, horizon_s: float, knows: str, band: float = 2.0):
    """(X, y, [(scenario, sample)]) over the 1 Hz ticks with |cte| >= band."""
    X, y, who = [], [], []
    t0 = max(t0_s, 3.0)  # three 1 s lags
    for i, (samples, first_s, _) in enumerate(free):
        hist = error_history(samples) if knows == "history" else None
        for j in decision_ticks(samples, first_s, t0)[::MAX_CADENCE_HZ]:
            if abs(samples[j, 0]) < band:
                continue
            X.append(features(samples, int(j), knows, hist))
            y.append(float(not math.isnan(first_s) and first_s <= j / MAX_CADENCE_HZ + horizon_s))
            who.append((i, int(j)))
    return np.asarray(X), np.asarray(y), who


# -- warnings: the cte policy itself, replayed -------------------------------------------------
def warning_timelines(free, scenarios, forecaster, policies, needed_s: float, t0_s: float):
    """Per policy variant, the alarm_events Timelines of every run: ``policies`` is a list of
    (PolicyConfig, (q, step, bound) or None) for the cte requirement; each run is replayed
    through ``companion.policy.RequirementPolicy`` at 1 Hz from ``t0_s`` to its end (the
    warnings-only arm: warnings never act on the world), with the core's adaptation of the
    decision quantile when given. Warned: a cycle in WARNING or CRITICAL."""
    from companion.decisions import Forecast, Metric, PolicyState, Requirement
    from companion.policy import RequirementPolicy
    from models.alarm_events import Timeline, intervals

    spec = forecaster.spec
    stride = round(spec.dt_s * MAX_CADENCE_HZ)
    req, dt = Requirement.CTE, spec.dt_s
    warned_states = (PolicyState.WARNING, PolicyState.CRITICAL)
    out = [[] for _ in policies]
    for samples, sc in zip((f[0] for f in free), scenarios, strict=True):
        t_all = np.arange(len(samples)) / MAX_CADENCE_HZ
        violations = {
            "cte": intervals(t_all, np.abs(samples[:, 0]) >= 5.0),
            "he": intervals(t_all, np.abs(samples[:, 1]) >= 5.0),
        }
        ticks = np.arange(int(math.ceil(t0_s * MAX_CADENCE_HZ)), len(samples), stride)
        qs = np.asarray(forecaster.predict_batch(windows_at(samples, sc, spec, ticks, stride)))
        y = np.abs(samples[ticks, 0]) - 5.0
        for v, (cfg, adapt) in enumerate(policies):
            policy = RequirementPolicy(req, cfg, act=True)
            tails = qs[:, :, spec.quantiles.index(cfg.quantile)]
            if adapt is not None:
                tails = tails + adaptation_offsets(ticks, y, tails, spec, adapt)
            warned = []
            for r, tick in enumerate(ticks):
                t_ns = int(round(tick / MAX_CADENCE_HZ * 1e9))
                f = Forecast.from_tail(req, t_ns, dt, spec.quantiles, qs[r], cfg.quantile, tails[r])
                cte, est = float(samples[tick, 0]), float(samples[tick, 2])
                m = Metric(req, cte, est, 5.0, float(y[r]))
                decision, _, _ = policy.step(t_ns, f, m, None, needed_s)
                warned.append(decision.state in warned_states)
            warn = {"cte": intervals(ticks / MAX_CADENCE_HZ, warned, t_all[-1])}
            out[v].append(Timeline(float(t_all[-1]), warn, violations))
    return out


# -- scoring ----------------------------------------------------------------------------------
def score(free, acted, fire: dict[int, float], t0_s: float, hours: float) -> dict:
    """The closed-loop bench's numbers for one gate: ``fire`` {scenario: decision time s}."""
    prevented = preventable = 0
    leads, fi_max = [], []
    for i, ((samples, fc, fh), (_, fc1, _)) in enumerate(zip(free, acted, strict=True)):
        if math.isnan(fc) and math.isnan(fh):
            if i in fire:
                fi_max.append(round(float(np.abs(samples[:, 0]).max()), 2))
            continue
        if math.isnan(fc) or fc < t0_s:
            continue
        preventable += 1
        prevented += math.isnan(fc1)
        if i in fire:
            leads.append(fc - fire[i])
    return {
        "prevented": prevented,
        "violations_preventable": preventable,
        "share_prevented": round(prevented / preventable, 3) if preventable else None,
        "share_prevented_ci95": wilson_ci95(prevented, preventable),
        "false_interventions": len(fi_max),
        "false_interventions_per_hour": round(len(fi_max) / hours, 2),
        "false_interventions_per_hour_ci95": poisson_rate_ci95(len(fi_max), hours),
        "median_lead_time_s": round(statistics.median(leads), 2) if leads else None,
        "fi_max_abs_cte_m": sorted(fi_max),
    }


def evaluate_gate(gate: dict, fire, free, scenarios, seed, t0_s, hours, workers, lowest):
    pilot = np.full(len(scenarios), np.inf)
    for i, t in fire.items():
        pilot[i] = t + PILOT_REACTION_S
    acted = run_all(scenarios, seed, pilot, workers=workers)
    return {**gate, **score(free, acted, fire, t0_s, hours), "lowest_fire_abs_cte_m": lowest}


def first_fires(free, hits) -> tuple[dict[int, float], float | None]:
    """{scenario: time of its first hit} and the smallest |cte| at a first hit; ``hits``:
    (scenario, sample index) in time order per scenario."""
    fire, lowest = {}, None
    for i, j in hits:
        if i not in fire:
            fire[i] = j / MAX_CADENCE_HZ
            a = abs(float(free[i][0][j, 0]))
            lowest = a if lowest is None else min(lowest, a)
    return fire, None if lowest is None else round(lowest, 2)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.gate_frontier", description=__doc__.split("\n")[0]
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    p.add_argument("--scenarios", type=int, default=2000)
    p.add_argument("--seed", type=int, default=20001, help="the scored draw")
    p.add_argument("--train-seed", type=int, default=20000, help="the classifier's training draw")
    p.add_argument("--start-limit", type=float, default=4.0, metavar="M_OR_DEG")
    p.add_argument("--min-forecastable", type=float, default=10.0, metavar="S")
    p.add_argument("--label-horizon", type=float, default=5.0, metavar="S")
    p.add_argument("--quantiles", default="0.95,0.975")
    p.add_argument("--margins", default="1,0.5,0")
    p.add_argument("--cadences", default="1,4", help="decisions per second (divisors of 4)")
    p.add_argument("--thresholds", default="0.5,0.7,0.8,0.85,0.9", help="classifier p")
    p.add_argument(
        "--adapt",
        default="0.1:1.5",
        metavar="STEP:BOUND,...",
        help="also score with online adaptation (1 Hz); the shipped cte setting 0.1:1.5; '' none",
    )
    p.add_argument("--adapt-quantile", type=float, default=0.975, help="the tracked level")
    p.add_argument("--gates", default="forecaster,classifier", help="which families to score")
    p.add_argument(
        "--warnings",
        default="",
        metavar="Q:DEBOUNCE:STEP,...",
        help="also replay the shipped cte policy with these decision quantiles, debounces and "
        "adaptation steps (bound 1.5 m; STEP 0: none) and count its warnings, e.g. 0.975:2:0.1",
    )
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    from companion.config import default_config
    from companion.decisions import Requirement
    from companion.stopping import measured_model
    from models.artifact import load_default

    t_start = time.time()
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr, flush=True))

    def say_row(*keys):
        say(json.dumps({k: rows[-1][k] for k in keys}))

    levels = [float(x) for x in args.quantiles.split(",")]
    margins = [float(x) for x in args.margins.split(",")]
    cadences = [int(x) for x in args.cadences.split(",")]
    adapts = [tuple(float(v) for v in a.split(":")) for a in args.adapt.split(",") if a]
    gates = set(args.gates.split(","))
    if not gates or gates - {"forecaster", "classifier"}:
        p.error("--gates: forecaster, classifier or both")
    if any(c < 1 or MAX_CADENCE_HZ % c for c in cadences):
        p.error(f"--cadences: each must divide {MAX_CADENCE_HZ}")
    t0 = args.min_forecastable
    forecaster = load_default("cte")
    if any(q not in forecaster.spec.quantiles for q in [*levels, args.adapt_quantile]):
        p.error(f"--quantiles: the model's levels are {forecaster.spec.quantiles}")
    base = default_config().policy_for(Requirement.CTE)
    warning_variants = []
    for v in filter(None, args.warnings.split(",")):
        try:
            q, deb, step = (float(x) for x in v.split(":"))
        except ValueError:
            p.error(f"--warnings {v!r}: expected QUANTILE:DEBOUNCE:STEP, e.g. 0.975:2:0.1")
        if q not in forecaster.spec.quantiles:
            p.error(f"--warnings: the model's levels are {forecaster.spec.quantiles}")
        cfg = dataclasses.replace(base, quantile=q, debounce_cycles=int(deb))
        warning_variants.append((cfg, (q, step, 1.5) if step > 0 else None))
    scen = scenarios_for(args.scenarios, args.seed, args.start_limit or None)
    free = run_all(scen, args.seed, record=True, parts=True, workers=args.workers)
    hours = sum(len(s) / MAX_CADENCE_HZ for s, fc, fh in free if math.isnan(fc) and math.isnan(fh))
    hours /= 3600.0
    if hours <= 0.0:
        p.error(f"--scenarios {args.scenarios}: no nominal run in the draw, nothing to score")
    say(f"free runs: {len(free)}, nominal {hours:.2f} h")
    rows = []
    stop = measured_model("ardupilot-plane", "manual")
    variants = [(None, cadences)] + [((args.adapt_quantile, *a), [1]) for a in adapts]
    variants = variants if "forecaster" in gates else []
    for adapt, cads in variants:
        breach = forecaster_breach(free, scen, forecaster, levels, t0, adapt)
        for q, cad, m in itertools.product(levels, cads, margins):
            needed = stop.needed_s(5.0, 1.0 / cad) + m  # pilot: speed-independent
            hits = [
                (i, int(j))
                for i, (ticks, tb) in enumerate(breach)
                for j, t in zip(ticks, tb[q], strict=True)
                if j % (MAX_CADENCE_HZ // cad) == 0 and t <= needed + 1e-9
            ]
            fire, lowest = first_fires(free, hits)
            gate = {"gate": "forecaster", "quantile": q, "cadence_hz": cad, "margin_s": m}
            gate["needed_s"] = round(needed, 3)
            gate["adapt"] = (
                None
                if adapt is None
                else dict(zip(("quantile", "step", "bound"), adapt, strict=True))
            )
            rows.append(
                evaluate_gate(gate, fire, free, scen, args.seed, t0, hours, args.workers, lowest)
            )
            say_row(
                "quantile",
                "cadence_hz",
                "margin_s",
                "adapt",
                "share_prevented",
                "false_interventions",
            )
    if "classifier" in gates:
        from sklearn.ensemble import HistGradientBoostingClassifier

        train_sc = scenarios_for(args.scenarios, args.train_seed, args.start_limit or None)
        train = run_all(train_sc, args.train_seed, record=True, parts=True, workers=args.workers)
        for knows in KNOWS:
            X, y, _ = feature_table(train, t0, args.label_horizon, knows)
            clf = HistGradientBoostingClassifier(max_iter=300, random_state=0).fit(X, y)
            Xs, _, who = feature_table(free, t0, args.label_horizon, knows)
            prob = clf.predict_proba(Xs)[:, 1]
            for thr in (float(x) for x in args.thresholds.split(",")):
                fire, lowest = first_fires(
                    free, [w for w, pr in zip(who, prob, strict=True) if pr >= thr]
                )
                gate = {"gate": "classifier", "knows": knows, "p": thr, "cadence_hz": 1}
                rows.append(
                    evaluate_gate(
                        gate, fire, free, scen, args.seed, t0, hours, args.workers, lowest
                    )
                )
                say_row("knows", "p", "share_prevented", "false_interventions")
    warning_rows = []
    if warning_variants:
        from models.alarm_events import alarm_event_metrics

        needed = stop.needed_s(5.0, 1.0) + default_config().stopping.margin_s
        tls = warning_timelines(free, scen, forecaster, warning_variants, needed, t0)
        for (cfg, adapt), tl in zip(warning_variants, tls, strict=True):
            ev = alarm_event_metrics(tl, {"cte": forecaster.spec.horizon * forecaster.spec.dt_s})
            row = {"quantile": cfg.quantile, "debounce_cycles": cfg.debounce_cycles}
            row["adapt_step"] = 0.0 if adapt is None else adapt[1]
            warning_rows.append(row | {"cte": ev["cte"].to_json()})
            say(json.dumps(warning_rows[-1]))
    result = {
        "bench": "gate_frontier",
        "scenarios": args.scenarios,
        "seed": args.seed,
        "train_seed": args.train_seed if "classifier" in gates else None,
        "start_limit": args.start_limit,
        "min_forecastable_s": t0,
        "label_horizon_s": args.label_horizon,
        "action": "manual",
        "pilot_reaction_s": PILOT_REACTION_S,
        "stop_model": dataclasses.asdict(stop) | {"kind": stop.kind.value},
        "nominal_hours": round(hours, 3),
        "rows": rows,
        "warnings": warning_rows,
        "wall_s": round(time.time() - t_start, 1),
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
