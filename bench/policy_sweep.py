"""Which alert-policy settings meet the closed-loop goals with a given pair of forecasters?

    python -m bench.policy_sweep --json [--scenarios 60] [--profile ardupilot-rover]

1. Records every control cycle's forecasts and metrics of the warnings-only closed loop
   (harness/sim_driver.py: the same world, decoder and MonitorCore as the live loop) once
   per scenario: with no action the world never feels the monitor, so these inputs do not
   depend on the policy.
2. For each policy in the grid, replays ``companion.policy.RequirementPolicy`` over those
   inputs (the decision quantile re-read from the recorded quantile arrays), takes the first
   action request, and re-simulates the world alone with the autopilot's reaction to it
   (``sim_driver.world_outcome``, exactly the closed loop's stepping).
3. Reports, per policy, the same numbers as bench/closed_loop.py, ranked: goals met first
   (<= 1 false intervention per nominal hour), then the share of cte violations prevented.

Confirm a chosen policy with bench/closed_loop.py (``--config`` with that policy).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import statistics
import sys
import time

import numpy as np

# Scoring a policy over 150 recorded scenarios takes up to ~10 s on the shared CPU (the
# world re-simulations after each new action time), hence a focused grid. Warnings stay at the
# sensitive q=0.995; swept: the intervention's stricter rule (intervene_quantile must breach,
# within intervene_within_s when > 0, for intervene_cycles cycles) and whether he intervenes
# at all ("he_intervene": requirements.he.action intervene|warn). Tried before and dropped
# (150 scenarios, rover HOLD): the 108-setting timing grid (quantile 0.95-0.995, debounce 1-3,
# escalate_after_s 0-4, escalate_within_s 1-3: nothing <= 1/h at cte >= 0.9); the median as the
# intervention quantile (0 false interventions, cte prevented <= 0.67: too late at 1 Hz);
# intervene_margin 1-3 (no change to the false interventions: they happen at |cte| > 4 m);
# escalate_after_s 2 (identical to 1 with the gate).
GRID = {
    "quantile": (0.995,),
    "debounce_cycles": (2,),
    "escalate_after_s": (1.0,),
    "escalate_within_s": (1.0,),
    "intervene_quantile": (0.0, 0.95, 0.975, 0.995),
    "intervene_cycles": (1, 2),
    "intervene_within_s": (0.0, 1.0, 2.0),
    "he_intervene": (True, False),
    "cooldown_s": (10.0,),
    "hysteresis_cycles": (5,),
    "he_quantile": (0.0,),  # he's own decision quantile (requirements.he.policy); 0: "quantile"
    "he_debounce_cycles": (0,),  # he's own debounce; 0: "debounce_cycles"
    "margin_delta": (0.0,),  # s added to the recorded stop_needed_s: stopping.margin_s moved
}
# Not PolicyConfig fields: RequirementConfig.intervene of he, he's own decision quantile, the
# stop gate's margin change
_NOT_POLICY = ("he_intervene", "he_quantile", "he_debounce_cycles", "margin_delta")
# An intervene_quantile between two of the model's levels is replayed on a column
# interpolated between them (_with_level); the live monitor accepts only the model's levels.


def record(seed, scenario, cfg, forecasters, max_s: float = 400.0):
    """The warnings-only run and its per-cycle policy inputs: rows (t_ns, episode active,
    {req: (Forecast | None, Metric, no-forecast reason)}, stop_needed_s), the last the stopping
    model's lead that the intervention gate compares the breach time with (None without one)."""
    from harness.sim_driver import run_closed_loop

    rows: list = []

    def on_cycle(r):
        if r.decisions:
            per = {}
            for d in r.decisions:
                per[d.requirement] = (
                    r.forecast(d.requirement),
                    r.metric(d.requirement),
                    d.no_forecast,
                )
            rows.append((r.t_ns, r.episode.active, per, r.stop_needed_s))

    run = run_closed_loop(
        seed, cfg, forecasters, False, scenario=scenario, on_cycle=on_cycle, max_s=max_s
    )
    return run, rows


def _requantile(f, q: float):
    from companion.decisions import Forecast

    if f is None or abs(f.q - q) < 1e-12:
        return f
    qi = next(i for i, lv in enumerate(f.levels) if abs(lv - q) < 1e-9)
    return Forecast.from_tail(
        f.requirement, f.t_ns, f.dt_s, f.levels, f.quantiles, q, f.quantiles[:, qi], f.latency_ns
    )


def _with_level(f, q: float):
    """``f`` with a column for level ``q`` added when the model has none: interpolated per step
    on the normal-score scale between the nearest levels below and above (q0.8 between q0.5
    and q0.95: q0.5 + 0.512 (q0.95 - q0.5)); ``f`` itself when it has the level, when q is 0
    (the gate off) or outside the model's levels."""
    from statistics import NormalDist

    if f is None or q <= 0.0 or any(abs(lv - q) < 1e-9 for lv in f.levels):
        return f
    below = [lv for lv in f.levels if lv < q]
    above = [lv for lv in f.levels if lv > q]
    if not below or not above:
        return f
    lo, hi = max(below), min(above)
    z = NormalDist().inv_cdf
    w = (z(q) - z(lo)) / (z(hi) - z(lo))
    cols = f.quantiles[:, [f.levels.index(lo), f.levels.index(hi)]]
    col = cols[:, 0] + w * (cols[:, 1] - cols[:, 0])
    return dataclasses.replace(
        f, levels=(*f.levels, q), quantiles=np.column_stack([f.quantiles, col])
    )


def replay_policy(rows, pcfg, he_intervene: bool = True, he_pcfg=None, margin_delta: float = 0.0):
    """(alerts [(t_s, kind, req)], first action (t_s, req) or None, number of action
    requests) under policy ``pcfg`` (he under ``he_pcfg`` when given), the recorded
    ``stop_needed_s`` moved by ``margin_delta`` seconds (a change of stopping.margin_s)."""
    from companion.policy import RequirementPolicy

    pols = {}
    alerts, first, n_req = [], None, 0
    was_active = False
    for t_ns, active, per, needed in rows:
        if was_active and not active:
            for req, pol in pols.items():
                for a in pol.end_episode(t_ns):
                    alerts.append((t_ns / 1e9, a.kind.value, req.value))
        was_active = active
        for req, (f, m, reason) in per.items():
            pol = pols.get(req)
            if pol is None:
                act = he_intervene or req.value != "he"
                own = he_pcfg if he_pcfg is not None and req.value == "he" else pcfg
                pol = pols[req] = RequirementPolicy(req, own, act)
            f = _with_level(_requantile(f, pol.cfg.quantile), pol.cfg.intervene_quantile)
            lead = None if needed is None else needed + margin_delta
            _d, al, acts = pol.step(t_ns, f, m, reason, lead)
            alerts.extend((a.t_ns / 1e9, a.kind.value, req.value) for a in al)
            if acts:
                n_req += len(acts)
                if first is None:
                    first = (acts[0].t_ns / 1e9, req.value)
    return alerts, first, n_req


def warning_onsets(alerts) -> int:
    """Warning episodes: a WARNING or CRITICAL of a requirement not already warned (an
    escalation of an active warning is the same episode; a "clear" ends it)."""
    warned: set[str] = set()
    n = 0
    for _t, kind, r in alerts:
        if kind in ("predicted_violation", "escalation"):
            n += r not in warned
            warned.add(r)
        elif kind == "clear":
            warned.discard(r)
    return n


def _onset(alerts, req: str, t_v: float):
    onset = None
    for t, kind, r in alerts:
        if t > t_v + 1e-9 or r != req:
            continue
        if kind in ("predicted_violation", "escalation"):
            onset = t if onset is None else onset
        elif kind == "clear":
            onset = None
    return onset


def score(
    recs,
    pcfg,
    action: str,
    min_forecastable_s: float,
    cache: dict,
    he_intervene: bool = True,
    he_quantile: float = 0.0,
    he_debounce: int = 0,
    margin_delta: float = 0.0,
) -> dict:
    from harness.sim_driver import world_outcome

    he_pcfg = dataclasses.replace(
        pcfg,
        quantile=he_quantile or pcfg.quantile,
        debounce_cycles=he_debounce or pcfg.debounce_cycles,
    )
    res = {"cte": [0, 0, []], "he": [0, 0, []]}  # preventable, prevented, leads
    nominal_h = 0.0
    false_int = false_warn = 0
    false_by_req = {"cte": 0, "he": 0}
    for seed, sc, run, rows in recs:
        alerts, first, n_req = replay_policy(rows, pcfg, he_intervene, he_pcfg, margin_delta)
        off = {"cte": run.first_cte_violation_s, "he": run.first_he_violation_s}
        if off["cte"] is None and off["he"] is None:
            nominal_h += run.duration_s / 3600
            false_int += n_req  # every request, as if the operator resumed after each
            false_warn += warning_onsets(alerts)
            for r in false_by_req:
                false_by_req[r] += warning_onsets([a for a in alerts if a[2] == r])
            continue
        if first is None:
            on = off
        else:
            key = (seed, round(first[0], 3))
            if key not in cache:
                cache[key] = world_outcome(seed, sc, action, first[0])
            fc_v, fh_v, _m, _d = cache[key]
            on = {"cte": fc_v, "he": fh_v}
        for r in ("cte", "he"):
            t_v = off[r]
            if t_v is None or t_v < min_forecastable_s:
                continue
            res[r][0] += 1
            res[r][1] += on[r] is None
            o = _onset(alerts, r, t_v)
            if o is not None:
                res[r][2].append(t_v - o)
    out = {k: getattr(pcfg, k) for k in GRID if k not in _NOT_POLICY}
    out["he_intervene"] = he_intervene
    out["he_quantile"] = he_pcfg.quantile
    out["he_debounce_cycles"] = he_pcfg.debounce_cycles
    out["margin_delta"] = margin_delta
    for r, (n, k, leads) in res.items():
        out[f"{r}_preventable"] = n
        out[f"{r}_share_prevented"] = round(k / n, 3) if n else None
        out[f"{r}_median_lead_s"] = round(statistics.median(leads), 2) if leads else None
    out["nominal_hours"] = round(nominal_h, 3)
    out["false_interventions_per_hour"] = round(false_int / nominal_h, 2) if nominal_h else None
    out["false_warnings_per_hour"] = round(false_warn / nominal_h, 2) if nominal_h else None
    for r, n in false_by_req.items():
        out[f"{r}_false_warnings_per_hour"] = round(n / nominal_h, 2) if nominal_h else None
    return out


def _rank(r):
    fph = r["false_interventions_per_hour"]
    ok = fph is not None and fph <= 1.0
    return (not ok, -(r["cte_share_prevented"] or 0), -(r["he_share_prevented"] or 0), fph or 0)


def sweep(recs, cfg, actions, min_forecastable_s: float, top: int, grid_axes=None) -> dict:
    """{action: {"current_policy": row, "best": [rows]}} over ``grid_axes`` (default GRID)
    for recorded scenarios."""
    from tqdm import tqdm

    from companion.decisions import Requirement

    axes = grid_axes or GRID
    combos = list(itertools.product(*axes.values()))
    per_action = {}
    for action in actions:
        cache: dict = {}
        he_p = cfg.policy_for(Requirement.HE)
        cur = cfg.policy_for(Requirement.CTE)
        current = score(
            recs, cur, action, min_forecastable_s, cache, cfg.he.intervene, he_p.quantile,
            he_p.debounce_cycles,
        )  # fmt: skip
        grid = []
        for combo in tqdm(combos, desc=f"policies ({action})", file=sys.stderr):
            kw = dict(zip(axes, combo, strict=True))
            he_int = kw.pop("he_intervene")
            he_q, he_d = kw.pop("he_quantile"), kw.pop("he_debounce_cycles")
            delta = kw.pop("margin_delta")
            pcfg = dataclasses.replace(cur, **kw)
            grid.append(
                score(recs, pcfg, action, min_forecastable_s, cache, he_int, he_q, he_d, delta)
            )
        grid.sort(key=_rank)
        # The quietest policy that still prevents >= 90 % of the cte violations.
        ok90 = [r for r in grid if (r["cte_share_prevented"] or 0) >= 0.9]
        quiet = min(ok90, key=lambda r: r["false_interventions_per_hour"] or 0, default=None)
        per_action[action] = {
            "current_policy": current,
            "best": grid[:top],
            "quietest_cte90": quiet,
        }
    return per_action


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.policy_sweep", description=__doc__.split("\n")[0]
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    p.add_argument("--scenarios", type=int, default=60)
    p.add_argument("--seed0", type=int, default=5000)
    p.add_argument("--config", default=None)
    p.add_argument("--profile", choices=("ardupilot-plane", "ardupilot-rover"), default=None)
    p.add_argument("--start-limit", type=float, default=4.0)
    p.add_argument("--min-forecastable", type=float, default=10.0)
    p.add_argument("--test-forecaster", action="store_true")
    p.add_argument("--top", type=int, default=8)
    p.add_argument(
        "--recordings",
        metavar="IN.pkl",
        help="reuse `bench.closed_loop --save-recordings` instead of simulating",
    )
    p.add_argument(
        "--actions",
        default=None,
        help="comma-separated actions to evaluate on one recording (hold, manual, disarm); "
        "default: the config's",
    )
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2",
        help="replace one axis of the grid (keys: " + ", ".join(GRID) + "); repeatable",
    )
    p.add_argument("--save-recordings", metavar="OUT.pkl", help="keep the recordings for reuse")
    args = p.parse_args(argv)
    axes = dict(GRID)
    for item in args.grid:
        key, _, values = item.partition("=")
        if key not in GRID or not values:
            p.error(f"--grid {item!r}: expected KEY=V1,V2 with KEY one of {', '.join(GRID)}")
        cast = (lambda v: v.lower() in ("1", "true")) if key == "he_intervene" else float
        if key in (
            "debounce_cycles",
            "intervene_cycles",
            "hysteresis_cycles",
            "he_debounce_cycles",
        ):
            cast = int
        axes[key] = tuple(cast(v) for v in values.split(","))

    from tqdm import tqdm

    from models.threads import set_threads

    set_threads(1)
    from bench.closed_loop import bench_setup, scenarios_for

    cfg, fc, names = bench_setup(args)
    t0 = time.perf_counter()
    if args.recordings:
        import pickle

        with open(args.recordings, "rb") as f:
            recs = pickle.load(f)
        args.scenarios = len(recs)
    else:
        scen = scenarios_for(args.scenarios, args.seed0, args.start_limit or None)
        recs = []
        for i in tqdm(range(args.scenarios), desc="record", file=sys.stderr):
            run, rows = record(args.seed0 + i, scen[i], cfg, fc)
            recs.append((args.seed0 + i, scen[i], run, rows))

    if args.save_recordings:
        import pickle

        with open(args.save_recordings, "wb") as f:
            pickle.dump(recs, f)
    actions = args.actions.split(",") if args.actions else [cfg.action.action.value]
    per_action = sweep(recs, cfg, actions, args.min_forecastable, args.top, axes)
    combos = list(itertools.product(*axes.values()))
    print(
        json.dumps(
            {
                "bench": "policy_sweep",
                "models": names,
                "scenarios": args.scenarios,
                "start_limit": args.start_limit or None,
                "policies": len(combos),
                "actions": per_action,
                "wall_s": round(time.perf_counter() - t0, 1),
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
