"""How few false interventions could any monitor have? A full-state oracle in the closed loop.

    python -m bench.oracle_bound --json [--scenarios 425] [--seed0 11000] [--rollouts 100]

The closed-loop bench (bench/closed_loop.py) measures our monitor, which sees what the
autopilot and the learned estimator report. This bench replaces the monitor by an *oracle*
that knows the simulator's whole state (true position and heading, the estimator's hidden
error processes, a lock onto a parallel line while it is still sliding) and only lacks the
future's random draws. At every control tick of the warnings-only arm (1 Hz, the monitor's
cadence, from ``--min-forecastable`` s as the monitor) it copies the world ``--rollouts``
times with fresh noise (:func:`fork`) and estimates by Monte Carlo

- ``p_wait``: the probability of a cte violation (|cte| >= 5 m) within ``WAIT_HORIZON_S`` if
  the pilot is handed the aircraft one tick later than now (MANUAL, the plane profile's action:
  the pilot steers on the true state ``pilot_reaction_s`` after the command), i.e. the risk of
  not acting now;
- ``p_free``: the probability of a cte violation within ``--horizon`` s with no action (what
  the monitor's forecaster is asked).

The oracle acts at the first tick where ``p_wait >= p*`` (it cannot do better by acting when
waiting is safe); for every threshold p* of ``--thresholds`` the bench reports what the closed
loop reports (same scenario draw, world seeds and definitions as bench/closed_loop.py):
cte violations prevented (the enabled arm re-simulated with the true noise from the first
action, ``harness.sim_driver.world_outcome``), false interventions per nominal taxi hour
(``false_interventions``: onsets of ``p_wait >= p*`` in runs without any violation, counted
in the warnings-only arm as the closed loop counts every request; ``runs_with_false_intervention``
beside it). Every row is a policy actually run, so a point that a monitor knowing the state
can reach: what the budget asks is possible in this world where a row meets it. It is not a
strict bound on every monitor: acting earlier than the last moment prevents some violations
the oracle lets through (at the price of false interventions), the oracle acts only at the
1 Hz ticks, and with ``--rollouts`` 100 a threshold of 0.01 fires on one violating future of
100 (Monte Carlo noise adds false interventions at the smallest thresholds).

Restricted oracles (``--forget drift,lock,fast,level``): which part of that knowledge makes the
oracle's few false interventions? Each named part of the estimator's hidden error state is
redrawn in every fork from its law given the rest (:func:`forget_state`), so the oracle
acts on the risk an observer without that part would compute: ``drift`` (where the slowly
drifting error is heading: the OU process under its 4 s low-pass; its current level stays
known), ``lock`` (a lock's target and ramp; that a lock is on, and its current offset, stay
known), ``fast`` (the 0.4 s noise), ``level`` (the slow error's current level, known only to
``LEVEL_SD_M``). The enabled arm is re-simulated with the true noise as
before; only the oracle's decision changes.

The other question (``--rule free``): act at the first tick where ``p_free >= p*``, the
risk within the horizon with no action, which is what the monitor's forecaster answers (its
stop gate: the q0.95 path within the time a stop needs). ``--from-runs RUNS.json``
recomputes the frontier from a ``--save-runs`` file under either rule without rolling out
again (only the enabled arms of the new first actions are simulated).

Ticks where |cte| < ``--gate`` m are not rolled out (p = 0 assumed); ``gate_check`` reports
the largest p seen in the band just above the gate, which says whether the gate is low enough.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

CTE_LIMIT_M = 5.0
WAIT_HORIZON_S = 8.0  # the pilot has the aircraft 2 s in, then 6 s to bring it back
DEFAULT_THRESHOLDS = (0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9)

# TaxiWorld per-vehicle arrays a fork copies (sim/world.py's state after any step()).
_VEHICLE_STATE = (
    "along_m",
    "cte_m",
    "he_rad",
    "speed_mps",
    "steer_rad",
    "steer_cmd_rad",
    "accel_cmd_mps2",
    "distance_m",
    "done",
    "brake",
    "_brake_t0",
    "pilot",
    "n_estimates",
    "new_estimate",
    "taxi_distance_m",
    "cte_est_m",
    "he_est_rad",
)


# What a restricted oracle may be made to forget (``--forget``): hidden parts of the
# estimator's error state (sim/perception.py), each redrawn per fork from its distribution
# given what the oracle still knows (module doc, "Restricted oracles").
FORGETTABLE = ("drift", "lock", "fast", "level")
# ``level``: how well the error's current level is known, as the cte error's standard
# deviation in metres at degradation 1 (about the 0.4 s noise, 0.42 m, averaged over 3 ticks).
LEVEL_SD_M = 0.25


def forget_parts(forget) -> dict[str, float | None]:
    """``("drift", "level:0.5")`` -> ``{"drift": None, "level": 0.5}``; ValueError for a part
    not in FORGETTABLE, a value on another part than ``level``, or a bad or negative value."""
    parts: dict[str, float | None] = {}
    for item in forget:
        name, _, value = item.partition(":")
        if name not in FORGETTABLE:
            raise ValueError(f"cannot forget {name!r}: expected some of {FORGETTABLE}")
        if value and name != "level":
            raise ValueError(f"{item!r}: only level takes a value (level:M, metres)")
        try:
            v = float(value) if value else None
        except ValueError:
            raise ValueError(f"{item!r}: expected level:M with M in metres") from None
        if v is not None and not v >= 0.0:
            raise ValueError(f"{item!r}: the level's standard deviation must be >= 0 m")
        parts[name] = v
    return parts


def forget_state(st, rng: np.random.Generator, forget, params):
    """Redraw the parts ``forget`` of a fork's PerceptionState ``st`` (arrays of k copies) in
    place; ``params``: the world's sim.perception.PerceptionParams. ``drift``: the OU process
    under the low-pass, given its low-passed value (the error the estimator shows, up to its
    fast noise): Gaussian with mean the low-passed value and variance tau_smooth / (tau_slow +
    tau_smooth), which is the stationary law of an OU process of unit variance seen through a
    first-order low-pass; its low-passed value then keeps its level and loses its rate.
    ``lock``: a lock's target and ramp, given that a lock is on and its current offset (target
    on the offset's side, |target| uniform on [max(5.5, |offset|), 9] m, ramp uniform on
    [0.1, 0.35] m/s: the model's priors, with the same bounds). ``fast``: the 0.4 s OU noise,
    from its stationary law. ``level`` (or ``level:M``): the slow error's level (both
    components, the drift moved with it) shifted by Gaussian noise of ``LEVEL_SD_M`` (or M) m
    cte-equivalent: an observer that knows the level only that well (a sensitivity, not a
    posterior)."""
    tau_slow_s, tau_smooth_s = params.tau_slow_s, params.tau_smooth_s
    forget = forget_parts(forget)
    k = st.ou_slow.shape[0]
    if "drift" in forget:
        sd = (tau_smooth_s / (tau_slow_s + tau_smooth_s)) ** 0.5
        st.ou_slow[:] = st.slow_smooth + sd * rng.standard_normal(st.ou_slow.shape)
    if "fast" in forget:
        st.ou_fast[:] = rng.standard_normal(st.ou_fast.shape)
    if "level" in forget:
        # One unit of the low-passed OU is sd_cte * w_s metres of cte error (nominal_error).
        w_s = (params.slow_fraction * (tau_slow_s + tau_smooth_s) / tau_slow_s) ** 0.5
        sd_m = LEVEL_SD_M if forget["level"] is None else forget["level"]
        shift = (sd_m / (params.sd_cte_m * w_s)) * rng.standard_normal(st.ou_slow.shape)
        st.slow_smooth += shift
        st.ou_slow += shift
    if "lock" in forget and st.locked.any():
        lo = np.maximum(5.5, np.abs(st.lock_offset_m))
        side = np.where(
            st.lock_offset_m != 0.0, np.sign(st.lock_offset_m), np.sign(st.lock_target_m)
        )
        size = lo + (np.maximum(lo, 9.0) - lo) * rng.random(k)
        ramp = 0.1 + 0.25 * rng.random(k)
        st.lock_target_m[:] = np.where(st.locked, side * size, st.lock_target_m)
        st.lock_ramp_mps[:] = np.where(st.locked, ramp, st.lock_ramp_mps)


def fork(world, k: int, seed: int, forget=()):
    """``k`` copies of vehicle 0 of ``world`` (a sim.world.TaxiWorld) in a new world whose
    future randomness comes from ``seed`` (vehicle j: ``(seed, j)``): the same state, the
    same scenario and config, different futures; ``forget``: parts of the estimator's hidden
    state each copy draws afresh (:func:`forget_state`, from ``seed``)."""
    from sim.world import TaxiWorld

    w = TaxiWorld([world.scenarios[0]] * k, world.runway, seed, world.config)
    for name in _VEHICLE_STATE:
        setattr(w, name, np.repeat(np.asarray(getattr(world, name))[:1], k, axis=0))
    w.t_s, w.step_count = world.t_s, world.step_count
    w.coast = [world.coast[0]] * k
    src, dst = world.perception.state, w.perception.state
    for f in dataclasses.fields(src):
        setattr(dst, f.name, np.repeat(np.asarray(getattr(src, f.name))[:1], k, axis=0))
    w.perception._started = True
    if forget:
        # Its own stream: spawn key 2**20 is no vehicle's (the forks' vehicles are 0..k-1).
        rng = np.random.Generator(
            np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(1 << 20,)))
        )
        forget_state(dst, rng, forget, world.perception.params)
    return w


def violation_risk(
    world, k: int, seed: int, horizon_s: float, pilot_after_s: float | None, forget=()
) -> float:
    """Share of ``k`` forks of ``world`` reaching |cte| >= 5 m within ``horizon_s``, the pilot
    steering on the true state from ``pilot_after_s`` on (None: never)."""
    w = fork(world, k, seed, forget)
    t0 = w.t_s
    pilot_at = None if pilot_after_s is None else t0 + pilot_after_s
    hit = np.abs(w.cte_m) >= CTE_LIMIT_M
    while w.t_s < t0 + horizon_s - 1e-9 and not w.done.all():
        if pilot_at is not None and w.t_s >= pilot_at - 1e-9:
            w.pilot[:] = True
            pilot_at = None
        w.step()
        hit |= np.abs(w.cte_m) >= CTE_LIMIT_M
    return float(hit.mean())


def _fork_seed(run_seed: int, tick: int, kind: int) -> int:
    return ((run_seed * 100_003 + tick) * 4 + kind) & 0x7FFF_FFFF_FFFF


@dataclasses.dataclass(frozen=True)
class OracleRun:
    """The warnings-only arm of one scenario with the oracle's risks at its ticks."""

    seed: int
    duration_s: float
    cte_violation_s: float | None
    he_violation_s: float | None
    max_abs_cte_m: float
    ticks: tuple[tuple[float, float, float, float], ...]  # (t s, |cte| m, p_wait, p_free)

    @property
    def nominal(self) -> bool:
        return self.cte_violation_s is None and self.he_violation_s is None


def scan(
    seed: int,
    scenario,
    rollouts: int = 100,
    gate_m: float = 2.0,
    horizon_s: float = 5.0,
    earliest_s: float = 10.0,
    pilot_reaction_s: float = 1.0,
    max_s: float = 400.0,
    linger_s: float = 3.0,
    forget: tuple[str, ...] = (),
) -> OracleRun:
    """The warnings-only arm of ``seed`` (harness.sim_driver.world_outcome with no action);
    at every control tick from ``earliest_s`` until the first cte violation or the run's end
    where |cte| >= ``gate_m``, the oracle's p_wait and p_free (module doc)."""
    from harness.sim_driver import world_outcome

    ticks = []
    violated = False

    def on_step(world) -> None:
        nonlocal violated
        c = abs(float(world.cte_m[0]))
        violated = violated or c >= CTE_LIMIT_M
        cfg = world.config
        k, rest = divmod(world.step_count, cfg.steps_per_control)
        t = world.t_s
        if rest or violated or world.done[0] or t < earliest_s - 1e-9 or c < gate_m:
            return
        wait_s = cfg.control_period_s + pilot_reaction_s
        p_wait = violation_risk(
            world, rollouts, _fork_seed(seed, k, 0), WAIT_HORIZON_S, wait_s, forget
        )
        p_free = violation_risk(world, rollouts, _fork_seed(seed, k, 1), horizon_s, None, forget)
        ticks.append((round(t, 3), round(c, 3), p_wait, p_free))

    fc_v, fh_v, max_c, dur = world_outcome(
        seed, scenario, None, None, pilot_reaction_s, linger_s, max_s, on_step=on_step
    )
    return OracleRun(seed, dur, fc_v, fh_v, max_c, tuple(ticks))


def _scan_job(args):
    *pos, forget = args
    return scan(*pos, forget=forget)


def _outcome_job(args) -> float | None:
    from harness.sim_driver import world_outcome

    return world_outcome(*args, profile="ardupilot-plane")[0]


# Which risk the oracle acts on (``--rule``): the column of OracleRun.ticks.
RULES = {"wait": 2, "free": 3}


def first_action_s(run: OracleRun, p_star: float, rule: str = "wait") -> float | None:
    """The oracle's first action: the first tick with p_wait (rule ``free``: p_free) >= p_star
    (None: never)."""
    col = RULES[rule]
    return next((tick[0] for tick in run.ticks if tick[col] >= p_star), None)


def action_onsets(run: OracleRun, p_star: float, period_s: float = 1.0, rule: str = "wait") -> int:
    """Onsets of p_wait (or p_free) >= p_star over the run's rolled-out ticks (a tick not rolled
    out, below the gate, counts as p = 0, so consecutive means one control period apart)."""
    n, last, col = 0, None, RULES[rule]
    for tick in run.ticks:
        t = tick[0]
        if tick[col] >= p_star:
            if last is None or t - last > period_s + 1e-6:
                n += 1
            last = t
    return n


def frontier(runs, outcomes, thresholds, min_forecastable_s: float, rule="wait") -> list[dict]:
    """Per threshold: prevented share (``outcomes[(seed, p*)]``: the enabled arm's first cte
    violation s or None) and false interventions per nominal hour. Pure."""
    from bench.closed_loop import wilson_ci95
    from models.alarm_events import poisson_rate_ci95

    nominal = [r for r in runs if r.nominal]
    hours = sum(r.duration_s for r in nominal) / 3600.0
    out = []
    pre = [
        r for r in runs if r.cte_violation_s is not None and r.cte_violation_s >= min_forecastable_s
    ]
    for p in thresholds:
        prevented = sum(1 for r in pre if outcomes.get((r.seed, p), r.cte_violation_s) is None)
        fi = sum(action_onsets(r, p, rule=rule) for r in nominal)
        out.append(
            {
                "p_star": p,
                "violations_preventable": len(pre),
                "prevented": prevented,
                "share_prevented": round(prevented / len(pre), 3) if pre else None,
                "share_prevented_ci95": wilson_ci95(prevented, len(pre)),
                "false_interventions": fi,
                "false_interventions_per_hour": round(fi / hours, 2) if hours else None,
                "false_interventions_per_hour_ci95": poisson_rate_ci95(fi, hours),
                "runs_with_false_intervention": sum(
                    1 for r in nominal if first_action_s(r, p, rule) is not None
                ),
            }
        )
    return out


def evaluate(
    n: int,
    seed0: int,
    rollouts: int,
    gate_m: float,
    horizon_s: float,
    min_forecastable_s: float,
    thresholds,
    workers: int,
    start_limit: float = 4.0,
    progress: bool = True,
    save_runs: str | None = None,
    forget: tuple[str, ...] = (),
    rule: str = "wait",
) -> dict:
    """The frontier over ``n`` scenarios of the closed loop's draw; ``save_runs``: also write
    every run's ticks and the enabled arms' outcomes there (JSON) for another look."""
    from bench.closed_loop import scenarios_for

    scen = scenarios_for(n, seed0, start_limit or None)
    jobs = [
        (seed0 + i, scen[i], rollouts, gate_m, horizon_s, min_forecastable_s, forget)
        for i in range(n)
    ]
    from tqdm import tqdm

    bar = tqdm(total=n, desc="oracle", file=sys.stderr, disable=not progress)
    runs: list[OracleRun] = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for r in pool.map(_scan_job, jobs, chunksize=1):
            runs.append(r)
            bar.update(1)
    bar.close()
    by_seed = {seed0 + i: scen[i] for i in range(n)}
    return summarise(
        runs, by_seed, thresholds, min_forecastable_s, workers, gate_m, rule, save_runs
    )


def load_runs(path: str) -> list[OracleRun]:
    """The runs a ``--save-runs`` file holds (ValueError if it is not one)."""
    try:
        with open(path) as f:
            rows = json.load(f)["runs"]
        return [OracleRun(**{**r, "ticks": tuple(tuple(t) for t in r["ticks"])}) for r in rows]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
        raise ValueError(f"{path}: not a --save-runs file of bench.oracle_bound ({e})") from None


def summarise(
    runs: list[OracleRun],
    by_seed: dict,
    thresholds,
    min_forecastable_s: float,
    workers: int,
    gate_m: float,
    rule: str = "wait",
    save_runs: str | None = None,
) -> dict:
    """The frontier of the oracle acting on ``rule``'s risk (``wait``: p_wait, ``free``:
    p_free) over ``runs`` (their scenarios ``by_seed``): the enabled arm of each distinct
    (run, first action) pair is re-simulated with the true noise."""
    acts = sorted(
        {
            (r.seed, t_a)
            for r in runs
            if r.cte_violation_s is not None
            for t_a in (first_action_s(r, p, rule) for p in thresholds)
            if t_a is not None
        }
    )
    with ProcessPoolExecutor(max_workers=workers) as pool:
        jobs = [(s, by_seed[s], "manual", t_a) for s, t_a in acts]
        first_v = dict(zip(acts, pool.map(_outcome_job, jobs, chunksize=4), strict=True))
    outcomes = {
        (r.seed, p): first_v[(r.seed, t_a)]
        for r in runs
        if r.cte_violation_s is not None
        for p in thresholds
        if (t_a := first_action_s(r, p, rule)) is not None
    }
    if save_runs:
        with open(save_runs, "w") as f:
            json.dump(
                {
                    "runs": [dataclasses.asdict(r) for r in runs],
                    "enabled_arm_cte_violation_s": [[s, t, v] for (s, t), v in first_v.items()],
                },
                f,
            )
    nominal = [r for r in runs if r.nominal]
    band = [pw for r in runs for _t, c, pw, _pf in r.ticks if c < gate_m + 0.5]
    return {
        "nominal": {
            "scenarios": len(nominal),
            "taxi_hours": round(sum(r.duration_s for r in nominal) / 3600.0, 3),
            "runs_reaching_4m": sum(1 for r in nominal if r.max_abs_cte_m >= 4.0),
            "runs_reaching_4_5m": sum(1 for r in nominal if r.max_abs_cte_m >= 4.5),
        },
        "rule": rule,
        "frontier": frontier(runs, outcomes, thresholds, min_forecastable_s, rule),
        "gate_check": {
            "gate_m": gate_m,
            "ticks_in_band": len(band),
            "max_p_wait_below_gate_plus_0_5m": round(max(band), 3) if band else None,
        },
        "ticks_rolled_out": sum(len(r.ticks) for r in runs),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m bench.oracle_bound", description=__doc__.split("\n")[0]
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (the default)")
    p.add_argument("--scenarios", type=int, default=60)
    p.add_argument("--seed0", type=int, default=5000)
    p.add_argument("--rollouts", type=int, default=100, help="Monte Carlo futures per tick")
    p.add_argument("--gate", type=float, default=2.0, metavar="M", help="roll out where |cte| >= M")
    p.add_argument("--horizon", type=float, default=5.0, metavar="S", help="p_free's horizon")
    p.add_argument("--min-forecastable", type=float, default=10.0, metavar="S")
    p.add_argument("--start-limit", type=float, default=4.0, metavar="X")
    p.add_argument(
        "--thresholds", default=",".join(map(str, DEFAULT_THRESHOLDS)), metavar="P,P,..."
    )
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--save-runs", metavar="OUT.json", help="every run's ticks and outcomes")
    p.add_argument(
        "--forget",
        default="",
        metavar="PART,...",
        help="a restricted oracle: hidden state it does not know, of "
        f"{','.join(FORGETTABLE)} (level:M: known to M m, default {LEVEL_SD_M})",
    )
    p.add_argument(
        "--rule",
        choices=sorted(RULES),
        default="wait",
        help="act on p_wait (the risk of waiting one tick: the oracle) or p_free (the risk "
        "within --horizon with no action: what the monitor's forecaster is asked)",
    )
    p.add_argument(
        "--from-runs",
        metavar="RUNS.json",
        help="recompute the frontier from a --save-runs file (no rollouts; --rule may differ)",
    )
    args = p.parse_args(argv)
    forget = tuple(x for x in args.forget.split(",") if x)
    try:
        forget_parts(forget)
    except ValueError as e:
        p.error(f"--forget {args.forget!r}: {e}")
    try:
        thresholds = tuple(float(x) for x in args.thresholds.split(","))
    except ValueError:
        p.error(f"--thresholds {args.thresholds!r}: expected comma-separated numbers")
    if not all(0.0 < x <= 1.0 for x in thresholds):
        p.error(f"--thresholds {args.thresholds!r}: expected probabilities in (0, 1]")
    if args.scenarios < 1 or args.rollouts < 1 or args.workers < 1:
        p.error("--scenarios, --rollouts and --workers must be positive")
    t0 = time.perf_counter()
    if args.from_runs:
        from bench.closed_loop import scenarios_for

        try:
            runs = load_runs(args.from_runs)
        except ValueError as e:
            p.error(str(e))
        seeds = sorted(r.seed for r in runs)
        if not seeds or seeds != list(range(seeds[0], seeds[0] + len(seeds))):
            p.error(f"--from-runs {args.from_runs}: expected the runs of consecutive seeds")
        args.seed0, args.scenarios = seeds[0], len(seeds)
        scen = scenarios_for(args.scenarios, args.seed0, args.start_limit or None)
        by_seed = {args.seed0 + i: scen[i] for i in range(args.scenarios)}
        res = summarise(
            runs, by_seed, thresholds, args.min_forecastable, args.workers, args.gate, args.rule
        )
        res["from_runs"] = args.from_runs
        args.rollouts, forget = None, None  # as the saved runs were made: not in the file
    else:
        res = evaluate(
            args.scenarios,
            args.seed0,
            args.rollouts,
            args.gate,
            args.horizon,
            args.min_forecastable,
            thresholds,
            args.workers,
            args.start_limit,
            not args.quiet,
            args.save_runs,
            forget,
            args.rule,
        )
    result = {
        "bench": "oracle_bound",
        "scenarios": args.scenarios,
        "seeds": [args.seed0, args.seed0 + args.scenarios - 1],
        "profile": "ardupilot-plane",
        "action": "manual",
        "rollouts": args.rollouts,
        "wait_horizon_s": WAIT_HORIZON_S,
        "forget": None if forget is None else list(forget),
        **res,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
