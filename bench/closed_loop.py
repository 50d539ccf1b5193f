"""Closed loop over simulated scenarios, action enabled vs disabled: how many violations the
monitor prevents, how often it intervenes on nominal runs, and its lead time.

    python -m bench.closed_loop --json [--scenarios 60] [--seed0 5000] [--profile ardupilot-rover]
    python -m bench.closed_loop --case ads ...   (the lane-keeping car: bench/closed_loop_ads.py)

In-process, no sockets (harness/sim_driver.py): the emulator's world and telemetry builder,
MAVLink 2 bytes through the same Decoder, the same MonitorCore and ActionDispatcher as the live
app, the emulator's command semantics (HOLD/disarm brake, MANUAL: pilot after 1 s). Scenario i
runs on world seed ``seed0 + i``; scenarios are an LHS draw whose start |cte| and |he| are
within ``--start-limit`` (4 m / 4 deg: starting inside the limits, so a violation is something
the monitor could see coming), or with ``--start-limit 0`` the emulator's own draw per seed.

Per scenario the disabled arm runs first (warnings only: the world never feels the monitor);
the enabled arm is identical until the first action, so it is simulated only where the
disabled arm requested one, and otherwise copied (deterministic world and forecasters).

Definitions (per requirement r, thresholds 5 m / 5 deg):
- preventable violation: the disabled arm's first violation of r happens at or after
  ``--min-forecastable`` s (the forecaster needs its context window first); violations from the
  start (scenarios drawn outside the limits) are counted separately.
- prevented: the enabled arm never violates r.
- lead time: first violation minus the onset of the warning (WARNING or CRITICAL of r) that
  was active at it, in the disabled arm; missed when none was.
- false intervention: an action request in a nominal scenario (no violation of any
  requirement in the disabled arm), per hour of its taxiing; every request of the
  warnings-only arm counts (as if the operator resumed after each one), the conservative
  count: with the action enabled at most the first one happens per run.

- early prevention (``prevented_early``): a prevented violation whose first action request
  came more than ``EARLY_S`` (10 s) before the disabled arm's violation: the stop answered an
  earlier excursion that recovered and prevented this violation only by having stopped the
  vehicle. Counted as prevented all the same; ``share_prevented_within_10s`` leaves them out.

Event-level alarm metrics (``events``, per requirement; models/alarm_events.py): warnings as the
operator saw them in the warnings-only arm (a WARNING or CRITICAL of a requirement not already
warned, until its INFO clear or the run's end), per nominal taxi hour, the share followed by a
violation within the forecast horizon, the median warning duration.

Where the false alarms sit (``nominal.by_closest_approach``): the nominal runs grouped by
their largest true |cte| without the monitor, with their cte warnings and action requests (in
our world they all sit within 1.5 m of the limit: near misses, docs/ALARMS.md section 1).

Uncertainty (additive ``*_ci95`` keys): Wilson score intervals for the prevented shares, exact
(Garwood) Poisson intervals for the per-hour rates. The Poisson interval assumes independent
events; ``scenarios_with_false_intervention`` shows whether they cluster in a few runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import sys
import time

from models.alarm_events import poisson_rate_ci95


def _onset(run, req, t_v: float) -> float | None:
    onset = None
    for a in run.alerts:
        if a.t_s > t_v + 1e-9 or a.requirement != req.value:
            continue
        if a.kind in ("predicted_violation", "escalation"):
            if onset is None:
                onset = a.t_s
        elif a.kind == "clear":
            onset = None
    return onset


def timeline(run):
    """A ClosedLoopRun as models.alarm_events sees it (run time in s)."""
    from models.alarm_events import Timeline

    warns: dict[str, list[tuple[float, float]]] = {}
    since: dict[str, float] = {}
    for a in run.alerts:
        r = a.requirement
        if r is None:
            continue
        if a.kind in ("predicted_violation", "escalation") and r not in since:
            since[r] = a.t_s
        elif a.kind == "clear" and r in since:
            warns.setdefault(r, []).append((since.pop(r), a.t_s))
    for r, t0 in since.items():
        warns.setdefault(r, []).append((t0, run.duration_s))
    viol = {"cte": list(run.cte_violations), "he": list(run.he_violations)}
    return Timeline(run.duration_s, warns, viol)


def wilson_ci95(k: int, n: int) -> list[float] | None:
    """95 % Wilson score interval [lo, hi] for a share of ``k`` successes in ``n`` trials
    (None when n == 0)."""
    if n <= 0:
        return None
    z = 1.959963984540054
    p = k / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return [round(max(0.0, mid - half), 3), round(min(1.0, mid + half), 3)]


def scenarios_for(n: int, seed0: int, start_limit: float | None):
    """Scenario i: the emulator's draw for seed ``seed0 + i`` or, with ``start_limit``, one LHS
    draw of ``n`` with start |cte| and |he| within start_limit (m, deg) (seed ``seed0``)."""
    from sim.scenarios import ScenarioSpace, sample_scenarios

    if start_limit is None:
        return [sample_scenarios(1, seed0 + i)[0] for i in range(n)]
    lim = (-start_limit, start_limit)
    return sample_scenarios(n, seed0, ScenarioSpace(start_cte_m=lim, start_he_deg=lim))


EARLY_S = 10.0


def prevented_early(per_scenario: list[dict], req: str, min_forecastable_s: float) -> int:
    """Prevented violations of ``req`` (``"cte"``/``"he"``) whose first action request came more
    than EARLY_S before the disabled arm's violation, from ``per_scenario`` rows (module doc)."""
    n = 0
    for r in per_scenario:
        t_v, first = r[f"off_{req}_violation_s"], r["first_request"]
        if t_v is None or t_v < min_forecastable_s or first is None:
            continue
        n += r[f"on_{req}_violation_s"] is None and t_v - first[0] > EARLY_S
    return n


@dataclasses.dataclass(frozen=True)
class _WorldOnly:
    """The enabled arm's outcome from sim_driver.world_outcome (same fields as used below)."""

    first_cte_violation_s: float | None
    first_he_violation_s: float | None

    def first_violation_s(self, req):
        return self.first_cte_violation_s if req.value == "cte" else self.first_he_violation_s


def evaluate(
    n: int,
    seed0: int,
    cfg,
    forecasters,
    min_forecastable_s: float,
    progress=True,
    start_limit: float | None = None,
    full: bool = False,
    recordings: list | None = None,
    only_seeds: set[int] | None = None,
):
    """Both arms over ``n`` scenarios (``only_seeds``: just those of the same draw). The enabled arm is, per scenario with an action
    request, either re-simulated with the monitor in the loop (``full``) or the world replayed
    with the autopilot's reaction to the first request (``sim_driver.world_outcome``: the same
    stepping, tested equal). ``recordings`` (a list) receives the policy inputs per scenario
    for bench.policy_sweep."""
    from bench.policy_sweep import record
    from harness.sim_driver import run_closed_loop, world_outcome

    scen = scenarios_for(n, seed0, start_limit)
    rows = []
    it = range(n)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="closed loop", file=sys.stderr)
    action = cfg.action.action.value
    for i in it:
        seed = seed0 + i
        if only_seeds is not None and seed not in only_seeds:
            continue
        off, policy_rows = record(seed, scen[i], cfg, forecasters)
        if recordings is not None:
            recordings.append((seed, scen[i], off, policy_rows))
        on = None
        if off.outcomes and full:
            on = run_closed_loop(seed, cfg, forecasters, True, scenario=scen[i])
        elif off.outcomes and action != "warn":
            t_a = off.outcomes[0].t_ns / 1e9
            prof = cfg.action.profile.value
            on = _WorldOnly(*world_outcome(seed, scen[i], action, t_a, profile=prof)[:2])
        rows.append((seed, off, on))
    horizons = {r.value: f.spec.horizon * f.spec.dt_s for r, f in forecasters.items()}
    return summarize(rows, horizons, min_forecastable_s)


def prevention_summary(cases, min_forecastable_s: float) -> dict:
    """Prevented share and lead times of one requirement. ``cases``: per scenario that
    violated it in the warnings-only arm, (first violation s, the enabled arm never violated,
    onset of the warning active at the violation or None). Violations before
    ``min_forecastable_s`` are counted apart (module docstring)."""
    at_start = preventable = prevented = warned = 0
    leads: list[float] = []
    for t_v, was_prevented, onset in cases:
        if t_v < min_forecastable_s:
            at_start += 1
            continue
        preventable += 1
        prevented += bool(was_prevented)
        if onset is not None:
            warned += 1
            leads.append(t_v - onset)
    return {
        "violations_preventable": preventable,
        "violations_before_forecastable": at_start,
        "prevented": prevented,
        "share_prevented": round(prevented / preventable, 3) if preventable else None,
        "share_prevented_ci95": wilson_ci95(prevented, preventable),
        "warned_before_violation": warned,
        "median_lead_time_s": round(statistics.median(leads), 2) if leads else None,
        "min_lead_time_s": round(min(leads), 2) if leads else None,
    }


# Upper edges (m) of the nominal runs' closest approach to the cte limit: how near the limit the
# runs came in which the monitor warned or acted (docs/ALARMS.md section 1).
APPROACH_EDGES_M = (3.5, 4.0, 4.5, 4.8)


def closest_approach_bands(nominal) -> list[dict]:
    """The nominal runs grouped by their largest true |cte| without the monitor (below 3.5 m,
    3.5-4, 4-4.5, 4.5-4.8, at or above 4.8; None: no upper edge): runs, taxi hours, runs with
    a cte warning and the cte warnings (``warning_onsets``), runs with an action request and
    the requests. Where a budget's false alarms sit: far inside the limit or at its edge."""
    from bench.policy_sweep import warning_onsets

    out = [
        {
            "max_abs_cte_m": [lo, hi],
            "runs": 0,
            "taxi_hours": 0.0,
            "runs_warned_cte": 0,
            "cte_warnings": 0,
            "runs_with_request": 0,
            "requests": 0,
        }
        for lo, hi in zip((0.0, *APPROACH_EDGES_M), (*APPROACH_EDGES_M, None), strict=True)
    ]
    for r in nominal:
        band = out[sum(r.max_abs_cte_m >= e for e in APPROACH_EDGES_M)]
        warns = warning_onsets(
            [(a.t_s, a.kind, a.requirement) for a in r.alerts if a.requirement == "cte"]
        )
        band["runs"] += 1
        band["taxi_hours"] += r.duration_s / 3600.0
        band["runs_warned_cte"] += warns > 0
        band["cte_warnings"] += warns
        band["runs_with_request"] += bool(r.outcomes)
        band["requests"] += len(r.outcomes)
    for band in out:
        band["taxi_hours"] = round(band["taxi_hours"], 3)
    return out


def summarize(rows, horizons: dict[str, float], min_forecastable_s: float) -> dict:
    """The headline numbers from simulated outcomes (pure: tests give hand-made ones).

    ``rows``: (seed, off, on) per scenario; ``off`` the warnings-only run (a
    harness.sim_driver.ClosedLoopRun), ``on`` the enabled arm's outcome (anything with
    ``first_violation_s(req)``, ``first_cte_violation_s`` and ``first_he_violation_s``) or
    None when no action was requested (then the enabled arm is the disabled one).
    ``horizons``: forecast horizon (s) per requirement value, for the event metrics.
    Definitions in the module docstring."""
    from companion.decisions import Requirement

    out: dict = {}
    for req in (Requirement.CTE, Requirement.HE):
        cases = []
        for _seed, off, on in rows:
            t_v = off.first_violation_s(req)
            if t_v is not None:
                real = on if on is not None else off
                cases.append((t_v, real.first_violation_s(req) is None, _onset(off, req, t_v)))
        out[req.value] = prevention_summary(cases, min_forecastable_s)
    nominal = [
        off
        for _s, off, _on in rows
        if off.first_cte_violation_s is None and off.first_he_violation_s is None
    ]
    hours = sum(r.duration_s for r in nominal) / 3600.0
    false_int = sum(len(r.outcomes) for r in nominal)
    from bench.policy_sweep import warning_onsets

    false_warn = sum(
        warning_onsets([(a.t_s, a.kind, a.requirement) for a in r.alerts]) for r in nominal
    )
    all_int = sum(len(off.outcomes) for _s, off, _on in rows)
    out["nominal"] = {
        "scenarios": len(nominal),
        "taxi_hours": round(hours, 3),
        "false_interventions": false_int,
        "false_interventions_per_hour": round(false_int / hours, 2) if hours else None,
        "false_warnings_per_hour": round(false_warn / hours, 2) if hours else None,
        "false_interventions_per_hour_ci95": poisson_rate_ci95(false_int, hours),
        "false_warnings": false_warn,
        "false_warnings_per_hour_ci95": poisson_rate_ci95(false_warn, hours),
        "scenarios_with_false_intervention": sum(1 for r in nominal if r.outcomes),
    }
    by_req: dict[str, int] = {}
    for r in nominal:
        for o in r.outcomes:
            by_req[o.requirement.value] = by_req.get(o.requirement.value, 0) + 1
    out["nominal"]["false_interventions_by_requirement"] = by_req
    out["nominal"]["by_closest_approach"] = closest_approach_bands(nominal)
    from models.alarm_events import alarm_event_metrics

    ev = alarm_event_metrics([timeline(off) for _s, off, _on in rows], horizons)
    out["events"] = {r: m.to_json() for r, m in ev.items()}
    out["interventions_total"] = all_int
    out["per_scenario"] = [
        {
            "seed": seed,
            "start_cte_m": round(off.scenario.start_cte_m, 2),
            "start_he_deg": round(math.degrees(off.scenario.start_he_rad), 2),
            "off_cte_violation_s": off.first_cte_violation_s,
            "off_he_violation_s": off.first_he_violation_s,
            "duration_s": round(off.duration_s, 1),
            "requests": len(off.outcomes),
            "first_request": None
            if not off.outcomes
            else [round(off.outcomes[0].t_ns / 1e9, 2), off.outcomes[0].requirement.value],
            "on_cte_violation_s": None if on is None else on.first_cte_violation_s,
            "on_he_violation_s": None if on is None else on.first_he_violation_s,
        }
        for seed, off, on in rows
    ]
    for req in ("cte", "he"):
        o = out[req]
        early = prevented_early(out["per_scenario"], req, min_forecastable_s)
        o["prevented_early"] = early
        n = o["violations_preventable"]
        o["share_prevented_within_10s"] = round((o["prevented"] - early) / n, 3) if n else None
    out["enabled_arm_simulated"] = sum(1 for r in rows if r[2] is not None)
    lat = sorted(x for _s, off, _on in rows for x in off.forecast_latency_ms)
    if lat:
        out["forecast_latency_ms_p50"] = round(lat[len(lat) // 2], 3)
        out["forecast_latency_ms_p99"] = round(lat[min(len(lat) - 1, int(0.99 * len(lat)))], 3)
    return out


def bench_setup(args):
    """The config (``--config``, ``--profile`` with its default action) and its forecasters:
    (MonitorConfig, {Requirement: Forecaster}, model names). Shared with bench/policy_sweep.py."""
    from companion.app import load_forecasters
    from companion.config import DEFAULT_ACTION, ActionConfig, default_config, load_config
    from mavlink_io.profiles import AutopilotProfile

    cfg = load_config(args.config) if args.config else default_config()
    if args.profile:
        prof = AutopilotProfile(args.profile)
        cfg = dataclasses.replace(cfg, action=ActionConfig(prof, DEFAULT_ACTION[prof]))
    fc, names = load_forecasters(cfg, args.test_forecaster)
    return cfg, fc, names


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--case=ads" in argv or any(
        a == "--case" and i + 1 < len(argv) and argv[i + 1] == "ads" for i, a in enumerate(argv)
    ):
        from bench.closed_loop_ads import main as ads_main  # the lane-keeping car

        return ads_main(argv)
    p = argparse.ArgumentParser(
        prog="python -m bench.closed_loop", description=__doc__.split("\n")[0]
    )
    p.add_argument(
        "--case", choices=("act", "ads"), default="act", help="ads: bench.closed_loop_ads"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    p.add_argument("--scenarios", type=int, default=60)
    p.add_argument("--seed0", type=int, default=5000)
    p.add_argument("--config", default=None, help="monitor.yaml (default: built-in defaults)")
    p.add_argument(
        "--profile",
        choices=("ardupilot-plane", "ardupilot-rover"),
        default=None,
        help="autopilot profile, with its default action (default: the config's)",
    )
    p.add_argument("--min-forecastable", type=float, default=10.0, metavar="S")
    p.add_argument(
        "--start-limit",
        type=float,
        default=4.0,
        metavar="X",
        help="draw start |cte| <= X m and |he| <= X deg (LHS), so runs start inside the limits; "
        "0: the emulator's own draw per seed (often starting outside them)",
    )
    p.add_argument("--test-forecaster", action="store_true", help="analytic test model")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--details", action="store_true", help="include one row per scenario")
    p.add_argument(
        "--full",
        action="store_true",
        help="re-simulate the enabled arm with the monitor in the loop (slower; the default "
        "replays the world with the autopilot's reaction to the first request)",
    )
    p.add_argument(
        "--sweep",
        action="store_true",
        help="also rank alert-policy settings on the same recording (bench.policy_sweep)",
    )
    p.add_argument(
        "--sweep-actions",
        default=None,
        metavar="A,B",
        help="actions the sweep evaluates (hold, manual, disarm); default: the config's",
    )
    p.add_argument(
        "--save-recordings",
        metavar="OUT.pkl",
        help="keep the warnings-only recordings for `bench.policy_sweep --recordings`",
    )
    args = p.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    cfg, fc, names = bench_setup(args)
    t0 = time.perf_counter()
    limit = args.start_limit or None
    recs: list = []
    res = evaluate(
        args.scenarios,
        args.seed0,
        cfg,
        fc,
        args.min_forecastable,
        not args.quiet,
        limit,
        full=args.full,
        recordings=recs if args.sweep or args.save_recordings else None,
    )
    if not args.details:
        res.pop("per_scenario")
    goal_cte = res["cte"]["share_prevented"]
    fph = res["nominal"]["false_interventions_per_hour"]
    result = {
        "bench": "closed_loop",
        "in_process": True,
        "note": "no sockets; same Decoder, MonitorCore, ActionDispatcher and emulator command "
        "semantics as the live loop (harness/sim_driver.py)",
        "scenarios": args.scenarios,
        "seeds": [args.seed0, args.seed0 + args.scenarios - 1],
        "start_limit": limit,
        "models": names,
        "profile": cfg.action.profile.value,
        "action": cfg.action.action.value,
        # each requirement's own policy (requirements.<r>.policy over the top-level one)
        "policy": {
            r.value: dataclasses.asdict(cfg.policy_for(r)) for r in cfg.enabled_requirements
        },
        **res,
        "goals": {
            "cte_prevented_ge_0.9": goal_cte is not None and goal_cte >= 0.9,
            "false_interventions_per_hour_le_1": fph is not None and fph <= 1.0,
        },
        "enabled_arm": "re-simulated" if args.full else "world replay after the first request",
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    if args.sweep:
        from bench.policy_sweep import sweep

        acts = (args.sweep_actions or cfg.action.action.value).split(",")
        result["policy_sweep"] = sweep(recs, cfg, acts, args.min_forecastable, 5)
    if args.save_recordings:
        import pickle

        with open(args.save_recordings, "wb") as f:
            pickle.dump(recs, f)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
