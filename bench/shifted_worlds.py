"""Shifted test worlds: does online adaptation keep the decision quantile calibrated where the
world differs from training, and does it do no harm where it does not?

    python -m bench.shifted_worlds --json [--scenarios 20] [--seed0 90000] [--worlds a,b]

Worlds (the simulator, harness/sim_driver.py, with one thing changed from the training
world):

- ``nominal``: the training world;
- ``estimator_error_1.5x``: the learned component's nominal error 1.5x (SDs of cte and he);
- ``no_heading_bursts``: no heading-error bursts (what the he model's tail learnt is absent).
  Bursts are rare (~0.4 per 200 s run in the training world: 39 in the draw of 100 from seed
  90000, none in the draw of 12), so a small draw can be identical to ``nominal``;
- ``yaw_offset_2deg``: the reported yaw 2 deg off the true track (compass/EKF misalignment).
  While the vehicle rolls the monitor's he comes from its course over ground, not its yaw
  (companion/fusion.py), so this world differs from ``nominal`` only below
  ``course_min_speed_mps``: a check that the fusion removes the offset, not a shift the
  adaptation has to absorb;
- ``night_only``: every run at night (the hardest third of the training mix, alone).

Per world, two arms over the same scenarios (seeds ``seed0 + i``, start |cte| <= 4 m and
|he| <= 4 deg), each run after the other as one monitor would fly them, the adaptation state
carried from run to run (as the live monitor persists it): ``off`` (adapt_step 0: the tracker
only measures) and ``on`` (the config's adapt_step/adapt_bound, or ``--adapt`` values).

Reported per world and arm (``heading_bursts``: the bursts the world produced, 0 in
``no_heading_bursts``, so a draw that differs from ``nominal`` there is seen to):
- ``coverage``: per requirement, the share of realised steps of the decision quantile's
  forecast (companion/adaptation.py's scoring: the monitor's own fused metric interpolated at
  each step's time) at or below the adapted forecast, counted after ``--warmup`` seconds
  (120) of taxiing in that world; ``target`` = the decision quantile;
- ``events``: models/alarm_events.py over the warnings-only runs (false warnings per nominal
  hour, share of warnings followed by a violation, median warning duration, violations warned);
- ``prevented``: per requirement, violations (first at or after 10 s) the action prevented
  (the world replayed with the autopilot's reaction to the first action request, as
  bench/closed_loop.py), with a Wilson 95 % interval. The adaptation state follows the
  warnings-only arm.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

WORLDS = ("nominal", "estimator_error_1.5x", "no_heading_bursts", "yaw_offset_2deg", "night_only")
MIN_FORECASTABLE_S = 10.0


def world_setup(name: str):
    """(WorldConfig or None, yaw offset deg, period override or None) of a named world."""
    from companion.scenario import PeriodOfDay
    from sim.perception import PerceptionParams
    from sim.world import WorldConfig

    p = PerceptionParams()
    if name == "nominal":
        return None, 0.0, None
    if name == "estimator_error_1.5x":
        pp = dataclasses.replace(p, sd_cte_m=1.5 * p.sd_cte_m, sd_he_deg=1.5 * p.sd_he_deg)
        return WorldConfig(perception=pp), 0.0, None
    if name == "no_heading_bursts":
        return WorldConfig(perception=dataclasses.replace(p, burst_hazard_per_s=(0, 0, 0))), 0, None
    if name == "yaw_offset_2deg":
        return None, 2.0, None
    if name == "night_only":
        return None, 0.0, PeriodOfDay.NIGHT
    raise ValueError(f"world {name!r}: expected one of {list(WORLDS)}")


class _Coverage:
    """Counts of the trackers after the warm-up: snapshot at the first cycle past it."""

    def __init__(self, warmup_s: float) -> None:
        self.warmup_s = warmup_s
        self.taxi_s = 0.0
        self.last_t: int | None = None
        self.base: dict | None = None
        self.last: dict = {}

    def on_cycle(self, r) -> None:
        if r.episode.active:
            if self.last_t is not None:
                self.taxi_s += (r.t_ns - self.last_t) / 1e9
            self.last_t = r.t_ns
        else:
            self.last_t = None
        if not r.adaptation:
            return
        counts = {req.value: (st.updates, st.misses, st.offsets) for req, st in r.adaptation}
        self.last = counts
        if self.base is None and self.taxi_s >= self.warmup_s:
            self.base = counts

    def end_run(self) -> None:
        self.last_t = None

    def result(self, targets: dict[str, float]) -> dict:
        out = {}
        for r, (u, m, offsets) in self.last.items():
            u0, m0, _ = (self.base or {}).get(r, (u, m, None))
            n = u - u0
            cov = 1.0 - (m - m0) / n if n else None
            out[r] = {
                "target": targets[r],
                "coverage": None if cov is None else round(cov, 4),
                "error_points": None if cov is None else round(100 * (cov - targets[r]), 2),
                "steps_scored": n,
                "final_offsets": [round(o, 3) for o in offsets],
            }
        return out


def run_arm(world: str, cfg, forecasters, scen, seed0: int, warmup_s: float, progress) -> dict:
    """One arm: every scenario in turn, the adaptation state carried along."""
    from bench.closed_loop import timeline, wilson_ci95
    from companion.decisions import Requirement
    from harness.sim_driver import run_closed_loop, world_outcome
    from models.alarm_events import alarm_event_metrics

    wc, yaw, _period = world_setup(world)
    action = cfg.action.action.value
    cov = _Coverage(warmup_s)
    carried: dict = {}
    timelines, prevented, preventable = [], dict.fromkeys("ch", 0), dict.fromkeys("ch", 0)
    bursts = 0

    def setup(core):
        core.restore_adaptation(carried)

    for i, sc in enumerate(scen):
        seed = seed0 + i
        holder = {}

        def on_cycle(r, holder=holder):
            cov.on_cycle(r)
            if r.adaptation:  # control cycles (a health-only poll result carries none)
                holder["last"] = r

        run = run_closed_loop(
            seed,
            cfg,
            forecasters,
            False,
            scenario=sc,
            on_cycle=on_cycle,
            world_config=wc,
            yaw_offset_deg=yaw,
            setup_core=setup,
        )
        cov.end_run()
        bursts += run.heading_bursts
        if "last" in holder:
            carried = dict(holder["last"].adaptation)
        timelines.append(timeline(run))
        on = None
        if run.outcomes and action != "warn":
            on = world_outcome(seed, sc, action, run.outcomes[0].t_ns / 1e9, world_config=wc)
        for k, req in (("c", Requirement.CTE), ("h", Requirement.HE)):
            t_v = run.first_violation_s(req)
            if t_v is None or t_v < MIN_FORECASTABLE_S:
                continue
            preventable[k] += 1
            if on is not None and on[0 if k == "c" else 1] is None:
                prevented[k] += 1
        if progress is not None:
            progress.update(1)
    targets = {req.value: cfg.policy_for(req).quantile for req in forecasters}
    horizons = {r.value: f.spec.horizon * f.spec.dt_s for r, f in forecasters.items()}
    ev = alarm_event_metrics(timelines, horizons)
    prev = {}
    for k, name in (("c", "cte"), ("h", "he")):
        n = preventable[k]
        prev[name] = {
            "violations_preventable": n,
            "prevented": prevented[k],
            "share_prevented": round(prevented[k] / n, 3) if n else None,
            "share_prevented_ci95": wilson_ci95(prevented[k], n),
        }
    return {
        "taxi_s": round(cov.taxi_s, 1),
        "heading_bursts": bursts,
        "coverage": cov.result(targets),
        "events": {r: m.to_json() for r, m in ev.items()},
        "prevented": prev,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.shifted_worlds", description=__doc__.split("\n")[0]
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    p.add_argument("--scenarios", type=int, default=20, help="runs per world and arm")
    p.add_argument("--seed0", type=int, default=90000)
    p.add_argument("--worlds", default=",".join(WORLDS), help="comma-separated world names")
    p.add_argument("--warmup", type=float, default=120.0, metavar="S", help="taxi s before scoring")
    p.add_argument("--config", default=None, help="monitor.yaml (default: built-in defaults)")
    p.add_argument(
        "--adapt",
        default=None,
        metavar="REQ:STEP:BOUND,...",
        help="the 'on' arm's adapt_step/adapt_bound per requirement, e.g. cte:0.05:1,he:0.1:3 "
        "(default: the config's; a requirement with step 0 there and not named stays off)",
    )
    p.add_argument("--profile", default="ardupilot-rover", choices=("ardupilot-rover",))
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)

    from bench.closed_loop import bench_setup, scenarios_for
    from companion.decisions import Requirement
    from models.threads import set_threads

    set_threads(1)
    args.test_forecaster = False
    cfg, fc, names = bench_setup(args)
    on_cfg = _with_adapt(cfg, args.adapt)
    off_cfg = _with_adapt(cfg, "cte:0:0,he:0:0")
    worlds = args.worlds.split(",")
    t0 = time.perf_counter()
    progress = None
    if not args.quiet:
        from tqdm import tqdm

        progress = tqdm(total=2 * len(worlds) * args.scenarios, desc="worlds", file=sys.stderr)
    out = {}
    for w in worlds:
        _wc, _yaw, period = world_setup(w)
        scen = scenarios_for(args.scenarios, args.seed0, 4.0)
        if period is not None:
            scen = [dataclasses.replace(s, period=period) for s in scen]
        out[w] = {
            arm: run_arm(w, c, fc, scen, args.seed0, args.warmup, progress)
            for arm, c in (("off", off_cfg), ("on", on_cfg))
        }
    if progress is not None:
        progress.close()
    adapt = {
        r.value: {
            "step": on_cfg.policy_for(r).adapt_step,
            "bound": on_cfg.policy_for(r).adapt_bound,
        }
        for r in Requirement
    }
    print(
        json.dumps(
            {
                "bench": "shifted_worlds",
                "scenarios_per_world": args.scenarios,
                "seeds": [args.seed0, args.seed0 + args.scenarios - 1],
                "warmup_s": args.warmup,
                "models": names,
                "profile": cfg.action.profile.value,
                "adaptation_on": adapt,
                "worlds": out,
                "wall_s": round(time.perf_counter() - t0, 1),
            }
        )
    )
    return 0


def _with_adapt(cfg, spec: str | None):
    """``cfg`` with per-requirement adapt_step/adapt_bound from ``REQ:STEP:BOUND,...``."""
    if not spec:
        return cfg
    from companion.decisions import Requirement

    for item in spec.split(","):
        name, step, bound = item.split(":")
        req = Requirement(name)
        pol = dataclasses.replace(
            cfg.policy_for(req), adapt_step=float(step), adapt_bound=float(bound)
        )
        cfg = dataclasses.replace(
            cfg, **{name: dataclasses.replace(cfg.requirement(req), policy=pol)}
        )
    return cfg


if __name__ == "__main__":
    raise SystemExit(main())
