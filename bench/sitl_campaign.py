"""Closed loop through real ArduPilot: the closed-loop bench's scenarios driven in SITL.

    python -m bench.sitl_campaign --vehicle rover|plane --scenarios N --speedup S --json
        [--seed0 5000] [--workers 2] [--start-limit 4] [--max-gap 1] [--out DIR]
        [--in-process] [--rows OUT/rows.jsonl]

Online adaptation (companion/adaptation.py) is carried from scenario to scenario on each SITL
instance (both arms of a scenario start from the previous warnings-only arm's state), as a
companion that stays up across taxi runs keeps it; ``--no-carry-adaptation``: afresh each run.

``--rows`` summarises an earlier campaign's rows (one per scenario, written as each ends, so a
campaign cut short keeps what it ran); give it that campaign's ``--scenarios``: the LHS draw
depends on its size, and ``--in-process`` then runs bench.closed_loop on the same draw,
restricted to the scenarios SITL completed.

Scenario i is bench.closed_loop's (world seed ``seed0 + i``, the same LHS draw), driven by the
SITL driver (sim/sitl_driver.py: our perception-error model and the study's controller on the
real vehicle) with the companion started as a user starts it, on the vehicle's default action
(rover HOLD, plane MANUAL). Per scenario the warnings-only arm runs first (``--no-action``);
the action arm runs only where that arm requested an action (elsewhere the two would be the
same run: the bench's shortcut, which SITL's small run-to-run jitter does not invalidate for a
run without any request). ``--workers`` SITL instances run side by side (each its own instance
number, one run after another on it: sim/sitl_session.py).

Definitions are bench.closed_loop's (its docstring): a preventable violation happens at or
after ``--min-forecastable`` s in the warnings-only arm; prevented: the action arm never
violates; lead time: the violation minus the onset of the warning active at it (warnings as
the ground station heard them, in simulated time); false interventions: requests in nominal
runs (no violation of either requirement) per nominal hour; intervals: Wilson (shares), exact
Garwood Poisson (rates), from bench/closed_loop.py. Added here:

- per requirement, false warnings per nominal hour and the share of nominal time spent in
  WARNING or CRITICAL (from the companion's cycle log): a requirement that cries wolf for
  minutes on an honest run (issue 11's he, CRITICAL for 85 s) shows there;
- ``ack_latency_ms``: COMMAND_ACK after the command, on the companion's clock;
- ``stops``: for the actions taken, travel from the mode change to rest, lateral travel, the
  true |cte| at rest, and how far the vehicle went past the point where it would have had to
  start stopping to end at the threshold (``past_stop_point_m``: > 0 = the stop began too late);
- ``sim_per_wall``: the speed-up SITL achieved (the companion's clock assumes ``--speedup``);
- ``scenarios_stalled_excluded``: scenarios left out because the driver fell behind SITL by
  more than ``--max-gap`` simulated s (a starved process on a loaded machine steers on stale
  poses: that run is not the study's vehicle any more), with their seeds;
- ``--in-process``: bench.closed_loop on the same seeds and config, side by side, and whether
  the two agree within their intervals.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import statistics
import sys
import time
import traceback
from pathlib import Path

from bench.closed_loop import poisson_rate_ci95, prevention_summary

VEHICLE_PROFILE = {"rover": "ardupilot-rover", "plane": "ardupilot-plane"}


# -- one scenario in SITL ----------------------------------------------------------------------
def _warning_intervals(texts, t0: float, end_s: float) -> dict[str, list[list[float]]]:
    """Per requirement, [start, end] of each warning the ground station heard (WARNING or
    CRITICAL opens one, INFO "clear" closes it), in run time."""
    out: dict[str, list[list[float]]] = {"cte": [], "he": []}
    for t in texts:
        for req in out:
            lab = req.upper() + " "
            if not t.text.startswith(lab):
                continue
            ts = round(t.t_s - t0, 3)
            iv = out[req]
            is_open = bool(iv) and iv[-1][1] is None
            if t.severity <= 4 and ("breach" in t.text or "CRIT" in t.text):
                if not is_open:
                    iv.append([ts, None])
            elif "clear" in t.text and is_open:
                iv[-1][1] = ts
    for iv in out.values():
        if iv and iv[-1][1] is None:
            iv[-1][1] = round(end_s, 3)
    return out


def _alarm_seconds(cycles_path: Path | None) -> dict[str, float]:
    """Seconds of the run each requirement spent in WARNING or CRITICAL (cycle log states,
    each cycle standing for the time to the next one)."""
    out = {"cte": 0.0, "he": 0.0}
    if cycles_path is None or not cycles_path.exists():
        return out
    rows = [json.loads(x) for x in cycles_path.read_text().splitlines() if x.strip()]
    rows = [r for r in rows if r.get("decisions")]
    for a, b in zip(rows, rows[1:], strict=False):
        dt = (b["t_ns"] - a["t_ns"]) / 1e9
        for req, d in a["decisions"].items():
            if d["state"] in ("warning", "critical") and req in out:
                out[req] += dt
    return out


def _arm_row(r) -> dict:
    o = r.outcome
    s = r.summary
    t0 = r.t0_sim if r.t0_sim is not None else 0.0
    acts = s.get("actions", [])
    lat = [
        (a["done_t_ns"] - a["t_ns"]) / 1e6
        for a in acts
        if not a["suppressed"] and a["done_t_ns"] is not None and a["result"] == "ACCEPTED"
    ]
    return {
        "outcome": o.to_dict(),
        "requests": len(acts),
        "results": [a["result"] if not a["suppressed"] else "suppressed" for a in acts],
        "first_request_req": acts[0]["requirement"] if acts else None,
        "ack_latency_ms": lat,
        "warnings": _warning_intervals(r.gcs_texts, t0, o.duration_s),
        "alarm_s": _alarm_seconds(r.cycles),
        "companion_heartbeat": r.companion_heartbeat,
    }


def run_scenario(
    session, scenario, seed: int, action_arm: bool = True, adaptation_from=None, extra=None
) -> tuple[dict, Path | None]:
    """Both arms of one scenario; both start from ``adaptation_from`` (the online adaptation
    state of the worker's previous warnings-only arm, None: afresh). Returns the row and this
    scenario's warnings-only adaptation state, for the next one."""
    off = session.run(
        scenario, seed, monitor=True, action_enabled=False, adaptation_from=adaptation_from,
        config_extra=extra,
    )  # fmt: skip
    row = {
        "seed": seed,
        "off": _arm_row(off),
        "on": None,
        "adaptation_carried": bool(adaptation_from),
    }
    if action_arm and row["off"]["requests"]:
        on = session.run(
            scenario, seed, monitor=True, action_enabled=True, adaptation_from=adaptation_from,
            config_extra=extra,
        )  # fmt: skip
        row["on"] = _arm_row(on)
    state = off.cycles.with_name("cycles.adaptation.json") if off.cycles is not None else None
    return row, state if state is not None and state.exists() else None


def _exit_on_sigterm() -> None:
    """SIGTERM raises SystemExit, so the finally blocks close SITL and the companion."""
    import signal

    def _raise(*_):
        raise SystemExit(143)

    signal.signal(signal.SIGTERM, _raise)


def _worker(
    vehicle, speedup, tasks, results, workdir, carry: bool = True, extra=None, parent=None
) -> None:
    from sim.sitl_session import SitlSession

    _exit_on_sigterm()
    session = None
    state = None  # the online adaptation, carried from scenario to scenario (``carry``)
    try:
        session = SitlSession(vehicle, speedup=speedup, workdir=workdir, keep=False).start()
        while True:
            if parent is not None and os.getppid() != parent:
                break  # the campaign is gone (killed): no one would read the next row
            task = tasks.get()
            if task is None:
                break
            i, scenario, seed = task
            try:
                row, new_state = run_scenario(
                    session, scenario, seed, adaptation_from=state, extra=extra
                )
                state = new_state if carry else None
                results.put((i, row))
            except Exception as exc:  # one failed run must not sink the campaign
                results.put((i, {"seed": seed, "error": f"{type(exc).__name__}: {exc}",
                                 "trace": traceback.format_exc()[-2000:]}))  # fmt: skip
                session.close()
                session = SitlSession(vehicle, speedup=speedup, workdir=workdir).start()
    finally:
        if session is not None:
            session.close()


def run_campaign(
    vehicle, n, seed0, speedup, workers, start_limit, out_dir, progress=True, carry=True,
    extra=None,
):  # fmt: skip
    from sim.sitl_session import bench_scenarios

    scen = bench_scenarios(n, seed0, start_limit)
    ctx = mp.get_context("spawn")
    tasks, results = ctx.Queue(), ctx.Queue()
    for i, sc in enumerate(scen):
        tasks.put((i, sc, seed0 + i))
    for _ in range(workers):
        tasks.put(None)
    procs = [
        ctx.Process(
            target=_worker,
            args=(
                vehicle,
                speedup,
                tasks,
                results,
                str(out_dir / f"w{k}") if out_dir else None,
                carry,
                extra,
                os.getpid(),
            ),  # fmt: skip
            daemon=False,
        )
        for k in range(workers)
    ]
    for p in procs:
        p.start()
    rows: dict[int, dict] = {}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc=f"SITL {vehicle}", file=sys.stderr)
    try:
        while len(rows) < n:
            if not any(p.is_alive() for p in procs) and results.empty():
                break
            try:
                i, row = results.get(timeout=5.0)
            except Exception:
                continue
            rows[i] = row
            if out_dir:
                with open(out_dir / "rows.jsonl", "a") as f:
                    f.write(json.dumps({"i": i, **row}) + "\n")
            if bar is not None:
                bar.update(1)
    finally:
        if len(rows) < n:  # interrupted (SIGTERM, ^C): stop the runs now, not after 30 s each
            for p in procs:
                if p.is_alive():
                    p.terminate()  # SIGTERM: the worker's finally closes SITL and companion
        for p in procs:
            p.join(timeout=30)
            if p.is_alive():
                p.terminate()
        if bar is not None:
            bar.close()
    return [rows[i] for i in sorted(rows)]


# -- metrics -----------------------------------------------------------------------------------
def _onset(warnings: list, t_v: float) -> float | None:
    onset = None
    for a, b in warnings:
        if a <= t_v + 1e-9 and b >= t_v - 1e-9:
            onset = a
    return onset


def _stalled(r: dict, max_gap_s: float) -> bool:
    arms = [a for a in (r["off"], r["on"]) if a]
    return any(a["outcome"].get("max_step_gap_s", 0.0) > max_gap_s for a in arms)


def summarise(
    rows: list[dict], min_forecastable_s: float, profile: str, action: str, max_gap_s: float = 1.0
) -> dict:
    from companion.stopping import measured_model

    ok = [r for r in rows if "error" not in r]
    out: dict = {"runs_failed": len(rows) - len(ok)}
    if len(ok) < len(rows):
        out["errors"] = [r["error"] for r in rows if "error" in r][:5]
    # A starved driver (a loaded machine) steers on stale poses: such scenarios are left out
    # and counted, never silently kept.
    stalled = [r for r in ok if _stalled(r, max_gap_s)]
    ok = [r for r in ok if not _stalled(r, max_gap_s)]
    out["scenarios_stalled_excluded"] = len(stalled)
    out["stalled_seeds"] = [r["seed"] for r in stalled]
    for req in ("cte", "he"):
        cases = []
        for r in ok:
            t_v = r["off"]["outcome"][f"first_{req}_violation_s"]
            if t_v is not None:
                real = r["on"] or r["off"]
                held = real["outcome"][f"first_{req}_violation_s"] is None
                cases.append((t_v, held, _onset(r["off"]["warnings"][req], t_v)))
        out[req] = prevention_summary(cases, min_forecastable_s)
    nominal = [
        r
        for r in ok
        if r["off"]["outcome"]["first_cte_violation_s"] is None
        and r["off"]["outcome"]["first_he_violation_s"] is None
    ]
    hours = sum(r["off"]["outcome"]["duration_s"] for r in nominal) / 3600.0
    false_int = sum(r["off"]["requests"] for r in nominal)
    nom: dict = {
        "scenarios": len(nominal),
        "taxi_hours": round(hours, 3),
        "false_interventions": false_int,
        "false_interventions_per_hour": round(false_int / hours, 2) if hours else None,
        "false_interventions_per_hour_ci95": poisson_rate_ci95(false_int, hours),
        "scenarios_with_false_intervention": sum(1 for r in nominal if r["off"]["requests"]),
    }
    for req in ("cte", "he"):
        fw = sum(len(r["off"]["warnings"][req]) for r in nominal)
        alarm = sum(r["off"]["alarm_s"][req] for r in nominal)
        longest = max((b - a for r in nominal for a, b in r["off"]["warnings"][req]), default=0.0)
        nom[req] = {
            "false_warnings": fw,
            "false_warnings_per_hour": round(fw / hours, 2) if hours else None,
            "false_warnings_per_hour_ci95": poisson_rate_ci95(fw, hours),
            "alarm_share_of_nominal_time": round(alarm / (hours * 3600), 4) if hours else None,
            "longest_warning_s": round(longest, 1),
        }
    out["nominal"] = nom
    lat = sorted(x for r in ok for arm in (r["off"], r["on"]) if arm for x in arm["ack_latency_ms"])
    out["ack_latency_ms"] = (
        {"n": len(lat), "median": round(statistics.median(lat), 1), "max": round(lat[-1], 1)}
        if lat
        else None
    )
    model = measured_model(profile, action)
    stops = []
    for r in ok:
        o = (r["on"] or {}).get("outcome")
        if not o or o["action_s"] is None:
            continue
        d = {
            "seed": r["seed"],
            "action_s": o["action_s"],
            "speed_mps": o["action_speed_mps"],
            "cte_at_action_m": o["action_cte_m"],
            "stop_distance_m": o["stop_distance_m"],
            "stop_lateral_m": o["stop_lateral_m"],
            "rest_abs_cte_m": None if o["rest_cte_m"] is None else abs(o["rest_cte_m"]),
            "max_abs_cte_m": round(o["max_abs_cte_m"], 3),
        }
        if o["stop_lateral_m"] is not None:
            # past the stop point: how much further than the threshold the stop ended
            d["past_stop_point_m"] = round(abs(o["rest_cte_m"]) - 5.0, 3)
        stops.append(d)
    out["stops"] = {
        "n": len(stops),
        "model_equivalent_time_s": model.equivalent_time_s(5.0) if model else None,
        "median_stop_distance_m": _med(s["stop_distance_m"] for s in stops),
        "median_stop_lateral_m": _med(s["stop_lateral_m"] for s in stops),
        "ended_past_threshold": sum(1 for s in stops if (s.get("past_stop_point_m") or -1) > 0),
        "median_past_stop_point_m": _med(s.get("past_stop_point_m") for s in stops),
        "per_action": stops,
    }
    spw = [arm["outcome"]["sim_per_wall"] for r in ok for arm in (r["off"], r["on"]) if arm]
    out["sim_per_wall"] = {"min": min(spw), "median": _med(spw)} if spw else None
    out["interventions_total"] = sum(r["off"]["requests"] for r in ok)
    out["action_arms_run"] = sum(1 for r in ok if r["on"])
    return out


def _med(xs):
    v = [x for x in xs if x is not None]
    return round(statistics.median(v), 3) if v else None


def _overlap(a, b) -> bool | None:
    if not a or not b:
        return None
    return a[0] <= b[1] and b[0] <= a[1]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.sitl_campaign", description=__doc__.split("\n")[0]
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    p.add_argument("--vehicle", choices=sorted(VEHICLE_PROFILE), default="rover")
    p.add_argument("--scenarios", type=int, default=60)
    p.add_argument("--seed0", type=int, default=5000)
    p.add_argument("--speedup", type=float, default=5.0)
    p.add_argument(
        "--max-gap",
        type=float,
        default=1.0,
        metavar="S",
        help="leave out scenarios whose driver stalled longer than S simulated s (default 1: "
        "one control period of the study's controller)",
    )
    p.add_argument("--workers", type=int, default=2, help="SITL instances side by side")
    p.add_argument("--start-limit", type=float, default=4.0, metavar="X")
    p.add_argument("--min-forecastable", type=float, default=10.0, metavar="S")
    p.add_argument("--out", default=None, help="keep per-run rows (rows.jsonl) and logs here")
    p.add_argument("--in-process", action="store_true", help="also bench.closed_loop, same seeds")
    p.add_argument("--rows", default=None, help="summarise an earlier --out's rows.jsonl instead")
    p.add_argument(
        "--no-carry-adaptation",
        action="store_true",
        help="every run's companion adapts afresh (default: each SITL instance's companion "
        "continues the online adaptation of its previous scenario, as one that stays up does)",
    )
    p.add_argument(
        "--config-extra",
        default=None,
        metavar="JSON",
        help='monitor.yaml sections merged over the defaults, e.g. \'{"policy": '
        '{"intervene_quantile": 0.995}}\' (reported in the JSON)',
    )
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    from companion.config import DEFAULT_ACTION
    from mavlink_io.profiles import AutopilotProfile
    from sim.sitl import sitl_missing_reason

    profile = VEHICLE_PROFILE[args.vehicle]
    action = DEFAULT_ACTION[AutopilotProfile(profile)].value
    t0 = time.monotonic()
    _exit_on_sigterm()
    try:
        extra = json.loads(args.config_extra) if args.config_extra else None
    except json.JSONDecodeError as exc:
        sys.stderr.write(f"bench.sitl_campaign: --config-extra: not JSON: {exc}\n")
        return 2
    if args.rows:
        rows = [json.loads(x) for x in Path(args.rows).read_text().splitlines() if x.strip()]
        rows = [r for r in sorted(rows, key=lambda r: r["i"])]
    else:
        why = sitl_missing_reason()
        if why:
            sys.stderr.write(f"bench.sitl_campaign: {why}\n")
            return 2
        out_dir = Path(args.out) if args.out else None
        if out_dir:
            out_dir.mkdir(parents=True, exist_ok=True)
        limit = args.start_limit or None
        rows = run_campaign(
            args.vehicle, args.scenarios, args.seed0, args.speedup, args.workers, limit, out_dir,
            not args.quiet, not args.no_carry_adaptation, extra,
        )  # fmt: skip
    res = summarise(rows, args.min_forecastable, profile, action, args.max_gap)
    result = {
        "bench": "sitl_campaign",
        "vehicle": args.vehicle,
        "profile": profile,
        "action": action,
        "scenarios": len(rows),
        # the LHS draw's size (a campaign cut short ran only some of its scenarios: --rows)
        "scenarios_drawn": max(args.scenarios, len(rows)),
        "seeds": [min(r["seed"] for r in rows), max(r["seed"] for r in rows)] if rows else None,
        "start_limit": args.start_limit or None,
        "speedup": args.speedup,
        "workers": args.workers,
        "adaptation_carried": any(r.get("adaptation_carried") for r in rows),
        "config_extra": extra,
        **res,
    }
    cte, fph = res["cte"]["share_prevented"], res["nominal"]["false_interventions_per_hour"]
    goal = 0.95 if args.vehicle == "rover" else 0.90
    result["goals"] = {
        f"cte_prevented_ge_{goal}": cte is not None and cte >= goal,
        "false_interventions_per_hour_le_1": fph is not None and fph <= 1.0,
        "violations_preventable_ge_60": res["cte"]["violations_preventable"] >= 60,
        "nominal_hours_ge_2": res["nominal"]["taxi_hours"] >= 2.0,
    }
    if args.in_process:
        done = {r["seed"] for r in rows if "error" not in r and not _stalled(r, args.max_gap)}
        n = max(args.scenarios, len(rows))
        result["in_process"] = _in_process(args, n, done, profile, res, extra)
    result["wall_s"] = round(time.monotonic() - t0, 1)
    print(json.dumps(result))
    return 0


def _in_process(args, n, seeds, profile, sitl, extra=None) -> dict:
    """bench.closed_loop on the scenarios SITL ran (and did not leave out): the LHS draw of
    ``n`` (the campaign's ``--scenarios``: the draw depends on its size), restricted to
    ``seeds``, with the campaign's ``--config-extra`` merged over the defaults as SITL's
    companion had it."""
    import argparse as _a

    from bench.closed_loop import bench_setup, evaluate
    from companion.config import config_from_dict, to_dict
    from sim.sitl_session import merge_sections

    cfg, fc, names = bench_setup(_a.Namespace(config=None, profile=profile, test_forecaster=False))
    if extra:
        cfg = config_from_dict(merge_sections(to_dict(cfg), extra))
    res = evaluate(
        n, args.seed0, cfg, fc, args.min_forecastable, not args.quiet, args.start_limit or None,
        only_seeds=seeds,
    )  # fmt: skip
    out = {
        "cte": {k: res["cte"][k] for k in ("violations_preventable", "prevented", "share_prevented", "share_prevented_ci95", "median_lead_time_s")},
        "nominal": {k: res["nominal"][k] for k in ("scenarios", "taxi_hours", "false_interventions", "false_interventions_per_hour", "false_interventions_per_hour_ci95")},
    }  # fmt: skip
    out["agree_within_intervals"] = {
        "cte_prevented": _overlap(res["cte"]["share_prevented_ci95"], sitl["cte"]["share_prevented_ci95"]),
        "false_interventions_per_hour": _overlap(
            res["nominal"]["false_interventions_per_hour_ci95"],
            sitl["nominal"]["false_interventions_per_hour_ci95"],
        ),
    }  # fmt: skip
    return out


if __name__ == "__main__":
    raise SystemExit(main())
