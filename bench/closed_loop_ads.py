"""Closed loop for the lane-keeping ADS: how many lane departures the monitor's HOLD prevents and
how often it stops the car on a nominal drive.

    python -m bench.closed_loop --case ads --json [--runs 200] [--seed0 70000] [--config configs/ads.yaml]

In-process (harness/sim_driver.py, as bench.closed_loop): the car on the lake circuit
(sim/ads/), the emulator's telemetry and steering-estimator output as MAVLink 2 bytes, the same
Decoder, MonitorCore and ActionDispatcher as live, Rover HOLD braking the car to a stop
(steering centred). Run i drives from a Latin-hypercube draw of (weather, intensity, start
position on the lap) (``--lhs-seed``) on world seed ``seed0 + i``, for ``--max-s`` s or until
the car first leaves the track.

The warnings-only arm runs first (its per-cycle forecasts recorded); the enabled arm is
identical until the first action request, so the world is replayed with the HOLD at that
request (sim_driver.world_outcome). ``--sweep`` scores other intervention rules on the same
recordings (``--save-recordings`` / ``--recordings`` keep them).

Each run's monitor is told that run's weather and intensity (its forecaster's static inputs),
as an operator configures them for a drive.

Definitions:
- departure: the car completely off the road (|cte| > 6.5 m + half the car), the event the
  simulator resets; preventable when it happens at or after ``--min-forecastable`` s (the
  forecaster's 3 s of context first); prevented: the enabled arm never departs.
- violation: |cte| >= 5 m (the requirement); counted the same way, for reference.
- lead time: departure (violation) time minus the onset of the warning active at it.
- false intervention: an action request in a nominal run (no violation in the warnings-only
  arm), per hour of its driving; every request of the warnings-only arm counts.

Uncertainty: Wilson score intervals for shares, Garwood (exact Poisson) for per-hour rates.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import pickle
import statistics
import sys
import time

from bench.closed_loop import EARLY_S, wilson_ci95
from models.alarm_events import poisson_rate_ci95


def told_the_weather(cfg, scenario):
    """The monitor config of one run: ``cfg`` with the run's weather and intensity in its
    ``scenario`` section, as the operator (or a weather service) sets them for each drive. The
    forecaster takes them as static inputs; told fog 90 % on a clear day (configs/ads.yaml's
    example), the shipped model's q0.995 put every clear-weather car 7 m off the centre in 3 s
    and the bench stopped two thirds of the clear runs (found 2026-12-18)."""
    sc = dataclasses.replace(
        cfg.scenario, weather=scenario.weather, intensity_pct=float(scenario.intensity_pct)
    )
    return dataclasses.replace(cfg, scenario=sc)


def record_runs(cfg, forecasters, scenarios, seed0: int, max_s: float, progress=True) -> list:
    """The warnings-only arm of every run with its per-cycle policy inputs (bench.policy_sweep
    ``record``): [(seed, scenario, run, rows)], each run's monitor told its weather
    (:func:`told_the_weather`). The expensive part; a policy is then scored on these without
    re-running the monitor (the world never felt it)."""
    from bench.policy_sweep import record

    recs = []
    it = enumerate(scenarios)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, total=len(scenarios), desc="ADS closed loop", file=sys.stderr)
    for i, sc in it:
        seed = seed0 + i
        run, rows = record(seed, sc, told_the_weather(cfg, sc), forecasters, max_s=max_s)
        recs.append((seed, sc, run, rows))
    return recs


def score_policy(recs, pcfg, max_s: float, min_s: float, cache: dict) -> dict:
    """Both arms under policy ``pcfg``: the first action request replayed from the recorded
    inputs (bench.policy_sweep.replay_policy), the world re-simulated with the HOLD at it
    (sim_driver.world_outcome, the closed loop's stepping). JSON-ready summary."""
    from bench.policy_sweep import _onset as onset_of
    from bench.policy_sweep import replay_policy
    from harness.sim_driver import world_outcome

    rows = []
    for seed, sc, off, prow in recs:
        alerts, first, n_req = replay_policy(prow, pcfg)
        on = None
        if first is not None:
            key = (seed, round(first[0], 3))
            if key not in cache:
                cache[key] = world_outcome(
                    seed, sc, "hold", first[0], max_s=max_s, with_departure=True
                )
            on = cache[key]
        rows.append((seed, sc, off, on, alerts, first, n_req))

    def block(kind: str) -> dict:
        preventable = prevented = early = warned = within10 = 0
        leads = []
        for _seed, _sc, off, on, alerts, first, _n in rows:
            t = off.first_departure_s if kind == "departure" else off.first_cte_violation_s
            if t is None:
                continue
            if t < min_s:
                early += 1
                continue
            preventable += 1
            # No request: the enabled arm is the warnings-only arm, so it happened there too.
            happened = on is None or on[4 if kind == "departure" else 0] is not None
            prevented += not happened
            within10 += (not happened) and t - first[0] <= EARLY_S
            onset = onset_of(alerts, "cte", t)
            if onset is not None:
                warned += 1
                leads.append(t - onset)
        return {
            "preventable": preventable,
            "before_forecastable": early,
            "prevented": prevented,
            "share_prevented": round(prevented / preventable, 3) if preventable else None,
            "share_prevented_ci95": wilson_ci95(prevented, preventable),
            # prevented by a stop that came within 10 s of it (not by stopping the car for an
            # earlier excursion that recovered)
            "share_prevented_within_10s": round(within10 / preventable, 3) if preventable else None,
            "warned_before": warned,
            "median_lead_time_s": round(statistics.median(leads), 2) if leads else None,
            "min_lead_time_s": round(min(leads), 2) if leads else None,
        }

    nominal = [r for r in rows if r[2].first_cte_violation_s is None]
    hours = sum(r[2].duration_s for r in nominal) / 3600.0
    false_int = sum(r[6] for r in nominal)  # every request, as if the driver resumed each time
    by_weather: dict[str, dict] = {}
    for _seed, sc, off, on, *_ in rows:
        w = by_weather.setdefault(
            sc.weather.name.lower(), {"runs": 0, "departures": 0, "prevented": 0}
        )
        w["runs"] += 1
        if off.first_departure_s is not None and off.first_departure_s >= min_s:
            w["departures"] += 1
            w["prevented"] += on is not None and on[4] is None
    lat = sorted(x for r in rows for x in r[2].forecast_latency_ms)
    return {
        "departure": block("departure"),
        "violation": block("violation"),
        "nominal": {
            "runs": len(nominal),
            "driving_hours": round(hours, 3),
            "false_interventions": false_int,
            "false_interventions_per_hour": round(false_int / hours, 2) if hours else None,
            "false_interventions_per_hour_ci95": poisson_rate_ci95(false_int, hours),
            "runs_with_false_intervention": sum(1 for r in nominal if r[6]),
        },
        "by_weather": by_weather,
        "driving_hours_total": round(sum(r[2].duration_s for r in rows) / 3600, 3),
        "forecast_latency_ms_p50": round(lat[len(lat) // 2], 3) if lat else None,
        "per_run": [
            {
                "seed": seed,
                "weather": sc.weather.name.lower(),
                "intensity_pct": sc.intensity_pct,
                "start_frac": sc.start_frac,
                "off_violation_s": off.first_cte_violation_s,
                "off_departure_s": off.first_departure_s,
                "duration_s": round(off.duration_s, 1),
                "requests": n_req,
                "first_request_s": None if first is None else round(first[0], 2),
                "on_violation_s": None if on is None else on[0],
                "on_departure_s": None if on is None else on[4],
            }
            for seed, sc, off, on, _a, first, n_req in rows
        ],
    }


# The policy sweep (--sweep): warnings unchanged (the decision quantile), the waits before the
# action (debounce, persistence after the WARNING) and the intervention's stricter rule. The
# gate's time is the stopping model's lead (configs: stopping.model measured), so
# intervene_within_s, the constant rule's, is not varied.
SWEEP_GRID = {
    "debounce_cycles": (1, 2),
    "escalate_after_s": (0.0, 1.0),
    "intervene_quantile": (0.5, 0.95, 0.975, 0.995),
    "intervene_cycles": (1, 3, 5),
    "intervene_margin": (0.0, 1.0, 2.0, 3.0),
}


def sweep(recs, base, max_s: float, min_s: float, top: int = 8) -> list[dict]:
    """Every SWEEP_GRID policy scored on ``recs``; ranked: the false-intervention goal met
    first, then departures prevented (within 10 s), then fewer false interventions."""
    cache: dict = {}
    out = []
    keys = list(SWEEP_GRID)
    for values in itertools.product(*(SWEEP_GRID[k] for k in keys)):
        pol = dataclasses.replace(base, **dict(zip(keys, values, strict=True)))
        res = score_policy(recs, pol, max_s, min_s, cache)
        d, n = res["departure"], res["nominal"]
        out.append(
            {
                **dict(zip(keys, values, strict=True)),
                "departures_prevented": d["share_prevented"],
                "departures_prevented_within_10s": d["share_prevented_within_10s"],
                "violations_prevented": res["violation"]["share_prevented"],
                "false_interventions_per_hour": n["false_interventions_per_hour"],
                "false_interventions": n["false_interventions"],
            }
        )

    def rank(r):
        fph = r["false_interventions_per_hour"] or 0.0
        return (
            fph > 1.0,
            -(r["departures_prevented"] or 0.0),
            -(r["departures_prevented_within_10s"] or 0.0),
            fph,
        )

    out.sort(key=rank)
    return out[:top]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.closed_loop --case ads", description=__doc__.split("\n")[0]
    )
    p.add_argument("--case", choices=("ads",), default="ads")
    p.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    p.add_argument("--runs", type=int, default=200)
    p.add_argument("--seed0", type=int, default=70000, help="world seed of run 0")
    p.add_argument("--lhs-seed", type=int, default=7, help="seed of the scenario draw")
    p.add_argument("--config", default="configs/ads.yaml", help="monitor config")
    p.add_argument("--max-s", type=float, default=120.0, help="longest run, simulated s")
    p.add_argument("--min-forecastable", type=float, default=5.0, metavar="S")
    p.add_argument("--test-forecaster", action="store_true", help="analytic test model")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--details", action="store_true", help="include one row per run")
    p.add_argument("--sweep", action="store_true", help="also rank SWEEP_GRID policies")
    p.add_argument("--save-recordings", metavar="OUT.pkl", help="keep the warnings-only runs")
    p.add_argument(
        "--recordings", metavar="IN.pkl", help="score saved runs instead of simulating (sweeps)"
    )
    args = p.parse_args(argv)

    from companion.app import load_forecasters
    from companion.config import load_config
    from models.threads import set_threads
    from sim.ads.scenarios import lhs_design

    set_threads(1)
    cfg = load_config(args.config)
    fc, names = load_forecasters(cfg, args.test_forecaster)
    t0 = time.perf_counter()
    if args.recordings:
        with open(args.recordings, "rb") as f:
            recs = pickle.load(f)
    else:
        scenarios = lhs_design(args.runs, args.lhs_seed)
        recs = record_runs(cfg, fc, scenarios, args.seed0, args.max_s, not args.quiet)
    if args.save_recordings:
        with open(args.save_recordings, "wb") as f:
            pickle.dump(recs, f)
    policy = cfg.policy_for(cfg.enabled_requirements[0])
    res = score_policy(recs, policy, args.max_s, args.min_forecastable, {})
    if not args.details:
        res.pop("per_run")
    if args.sweep:
        res["policy_sweep"] = sweep(recs, policy, args.max_s, args.min_forecastable)
    dep = res["departure"]["share_prevented"]
    fph = res["nominal"]["false_interventions_per_hour"]
    print(
        json.dumps(
            {
                "bench": "closed_loop",
                "case": "ads",
                "in_process": True,
                "runs": len(recs),
                "seeds": [recs[0][0], recs[-1][0]],
                "lhs_seed": args.lhs_seed,
                "models": names,
                "profile": cfg.action.profile.value,
                "action": cfg.action.action.value,
                "policy": dataclasses.asdict(policy),
                **res,
                "goals": {
                    "departures_prevented_ge_0.9": dep is not None and dep >= 0.9,
                    "false_interventions_per_hour_le_1": fph is not None and fph <= 1.0,
                },
                "wall_s": round(time.perf_counter() - t0, 1),
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
