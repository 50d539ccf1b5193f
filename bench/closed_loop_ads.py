"""Closed loop for the lane-keeping ADS: how many lane departures the monitor's HOLD prevents and
how often it stops the car on a nominal drive.

    python -m bench.closed_loop --case ads --json [--runs 200] [--seed0 70000] [--config configs/ads.yaml]

In-process (harness/sim_driver.py, as bench.closed_loop): the car on the lake circuit
(sim/ads/), the emulator's telemetry and steering-estimator output as MAVLink 2 bytes, the same
Decoder, MonitorCore and ActionDispatcher as live, Rover HOLD braking the car to a stop
(steering centred). Run i drives from a Latin-hypercube draw of (weather, intensity, start
position on the lap) (``--lhs-seed``) on world seed ``seed0 + i``, for ``--max-s`` s or until
the car first leaves the track.

The warnings-only arm runs first; the enabled arm is identical until the first action
request, so the world is replayed with the HOLD at that request (sim_driver.world_outcome).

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
import json
import statistics
import sys
import time

from bench.closed_loop import _onset, wilson_ci95
from models.alarm_events import poisson_rate_ci95


def _first_warning_onset(run, t: float) -> float | None:
    from companion.decisions import Requirement

    return _onset(run, Requirement.CTE, t)


def evaluate(cfg, forecasters, scenarios, seed0: int, max_s: float, min_s: float, progress=True):
    """Both arms over ``scenarios`` (AdsScenario); returns the JSON-ready summary."""
    from harness.sim_driver import run_closed_loop, world_outcome

    rows = []
    it = enumerate(scenarios)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, total=len(scenarios), desc="ADS closed loop", file=sys.stderr)
    for i, sc in it:
        seed = seed0 + i
        off = run_closed_loop(seed, cfg, forecasters, False, scenario=sc, max_s=max_s)
        on = None
        if off.outcomes:
            t_a = off.outcomes[0].t_ns / 1e9
            on = world_outcome(seed, sc, "hold", t_a, max_s=max_s, with_departure=True)
        rows.append((seed, sc, off, on))

    def block(kind: str) -> dict:
        preventable = prevented = early = warned = 0
        leads = []
        for _seed, _sc, off, on in rows:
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
            onset = _first_warning_onset(off, t)
            if onset is not None:
                warned += 1
                leads.append(t - onset)
        return {
            "preventable": preventable,
            "before_forecastable": early,
            "prevented": prevented,
            "share_prevented": round(prevented / preventable, 3) if preventable else None,
            "share_prevented_ci95": wilson_ci95(prevented, preventable),
            "warned_before": warned,
            "median_lead_time_s": round(statistics.median(leads), 2) if leads else None,
            "min_lead_time_s": round(min(leads), 2) if leads else None,
        }

    nominal = [off for _s, _sc, off, _on in rows if off.first_cte_violation_s is None]
    hours = sum(r.duration_s for r in nominal) / 3600.0
    false_int = sum(len(r.outcomes) for r in nominal)
    by_weather: dict[str, dict] = {}
    for _seed, sc, off, on in rows:
        w = by_weather.setdefault(
            sc.weather.name.lower(), {"runs": 0, "departures": 0, "prevented": 0}
        )
        w["runs"] += 1
        if off.first_departure_s is not None and off.first_departure_s >= min_s:
            w["departures"] += 1
            w["prevented"] += on is not None and on[4] is None
    lat = sorted(x for _s, _sc, off, _on in rows for x in off.forecast_latency_ms)
    return {
        "departure": block("departure"),
        "violation": block("violation"),
        "nominal": {
            "runs": len(nominal),
            "driving_hours": round(hours, 3),
            "false_interventions": false_int,
            "false_interventions_per_hour": round(false_int / hours, 2) if hours else None,
            "false_interventions_per_hour_ci95": poisson_rate_ci95(false_int, hours),
            "runs_with_false_intervention": sum(1 for r in nominal if r.outcomes),
        },
        "by_weather": by_weather,
        "driving_hours_total": round(sum(off.duration_s for _s, _sc, off, _on in rows) / 3600, 3),
        "forecast_latency_ms_p50": lat[len(lat) // 2] if lat else None,
        "per_run": [
            {
                "seed": seed,
                "weather": sc.weather.name.lower(),
                "intensity_pct": sc.intensity_pct,
                "start_frac": sc.start_frac,
                "off_violation_s": off.first_cte_violation_s,
                "off_departure_s": off.first_departure_s,
                "duration_s": round(off.duration_s, 1),
                "requests": len(off.outcomes),
                "first_request_s": None
                if not off.outcomes
                else round(off.outcomes[0].t_ns / 1e9, 2),
                "on_violation_s": None if on is None else on[0],
                "on_departure_s": None if on is None else on[4],
            }
            for seed, sc, off, on in rows
        ],
    }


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
    args = p.parse_args(argv)

    import torch

    from companion.app import load_forecasters
    from companion.config import load_config
    from sim.ads.scenarios import lhs_design

    torch.set_num_threads(1)
    cfg = load_config(args.config)
    fc, names = load_forecasters(cfg, args.test_forecaster)
    t0 = time.perf_counter()
    scenarios = lhs_design(args.runs, args.lhs_seed)
    res = evaluate(
        cfg, fc, scenarios, args.seed0, args.max_s, args.min_forecastable, not args.quiet
    )
    if not args.details:
        res.pop("per_run")
    dep = res["departure"]["share_prevented"]
    fph = res["nominal"]["false_interventions_per_hour"]
    print(
        json.dumps(
            {
                "bench": "closed_loop",
                "case": "ads",
                "in_process": True,
                "runs": args.runs,
                "seeds": [args.seed0, args.seed0 + args.runs - 1],
                "lhs_seed": args.lhs_seed,
                "models": names,
                "profile": cfg.action.profile.value,
                "action": cfg.action.action.value,
                "policy": dataclasses.asdict(cfg.policy_for(cfg.enabled_requirements[0])),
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
