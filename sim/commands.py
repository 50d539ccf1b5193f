"""Subcommands this room contributes to the `companion` CLI (see cli/main.py).

- ``companion dataset generate --scenarios N --seed S --out PATH [--workers W]``; with
  ``--case ads [--design study|lhs] [--runs N]`` the lane-keeping car (sim/ads/)
- ``companion dataset stats PATH [--json]``
  (``companion dataset from-logs`` is replay/commands.py's, in this ``dataset`` group)
- ``companion sim --seed S [--plot out.png] [--json]`` one offline episode; with ``--conn`` the
  live MAVLink emulator (``sim.emulator.run``) on the same world.

Handlers import their heavy modules lazily; user mistakes raise SimError (a bad dataset file: models.errors.DatasetError).
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def add_commands(parser: argparse.ArgumentParser, sub: argparse._SubParsersAction) -> None:
    """Register this room's subcommands on ``sub`` (top-level options on ``parser``)."""
    from sim.emulator_args import add_emulator_arguments

    ds = sub.add_parser("dataset", help="generate, inspect or build scenario datasets")
    ds_sub = ds.add_subparsers(dest="dataset_command", metavar="ACTION", parser_class=type(ds))
    ds.set_defaults(func=lambda a: _missing_action(ds))

    g = ds_sub.add_parser("generate", help="simulate LHS scenarios into a Parquet dataset")
    g.add_argument(
        "--case",
        choices=("act", "ads"),
        default="act",
        help="act: the taxiing aircraft (default); ads: the lane-keeping car on the circuit",
    )
    g.add_argument(
        "--design",
        choices=("study", "lhs"),
        default="study",
        help="ads only: the study's 31 one-lap runs (default) or --runs LHS scenarios",
    )
    g.add_argument("--runs", type=int, default=None, help="ads --design lhs: number of runs (300)")
    g.add_argument("--scenarios", type=int, default=1996, help="number of scenarios (1996)")
    g.add_argument("--seed", type=int, default=0, help="seed of scenarios and errors (0)")
    g.add_argument("--out", required=True, help="output Parquet file")
    g.add_argument("--workers", type=int, default=None, help="processes (default: all CPUs)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    g.set_defaults(func=_generate)

    s = ds_sub.add_parser("stats", help="summary statistics of a dataset file")
    s.add_argument("path", help="dataset Parquet file")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.set_defaults(func=_stats)

    p = sub.add_parser("sim", help="one simulated taxi run (offline), or the MAVLink emulator")
    p.add_argument("--seed", type=int, default=0, help="scenario and error seed (0)")
    p.add_argument("--period", choices=("morning", "afternoon", "night"), help="override")
    p.add_argument("--cloud", choices=("none", "low", "moderate", "high"), help="override")
    p.add_argument("--start-cte", type=float, default=None, help="override start cte, m")
    p.add_argument("--start-he", type=float, default=None, help="override start he, deg")
    p.add_argument(
        "--episode", type=int, default=None, help="replay episode I of the --scenarios dataset"
    )
    p.add_argument("--scenarios", type=int, default=1996, help="dataset size for --episode")
    p.add_argument("--plot", metavar="OUT.png", help="plot cte and he against the thresholds")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    add_emulator_arguments(p)
    p.set_defaults(func=_sim)


def _missing_action(p: argparse.ArgumentParser) -> int:
    p.print_help(sys.stderr)
    return 2


def _generate(args: argparse.Namespace) -> int:
    from models.dataset import save_dataset
    from sim.generate import generate_dataset

    t0 = time.perf_counter()
    if args.case == "ads":
        from sim.ads.generate import generate_ads_dataset

        ds = generate_ads_dataset(args.design, args.runs, args.seed)
    else:
        ds = generate_dataset(args.scenarios, args.seed, args.workers, progress=not args.quiet)
    save_dataset(ds, args.out)
    print(
        f"wrote {ds.n_episodes} episodes ({len(ds.columns['episode'])} steps) to {args.out} "
        f"in {time.perf_counter() - t0:.1f} s"
    )
    return 0


def _stats(args: argparse.Namespace) -> int:
    from models.dataset import load_dataset
    from sim.stats import dataset_stats

    ds = load_dataset(args.path)
    if ds.case == "ads":
        return _ads_stats(args, ds)
    st = dataset_stats(ds)
    if args.json:
        print(json.dumps(st, sort_keys=False))
        return 0
    print(f"{args.path}: {st['episodes']} episodes, {st['rows']} steps of {st['dt_s']} s")
    print(f"  mean duration {st['mean_duration_s']:.1f} s")
    print(
        f"  episodes with a violation in the test part: cte {100 * st['frac_cte_violation_test']:.1f}%"
        f", he {100 * st['frac_he_violation_test']:.1f}%"
    )
    for name, e in st["estimator_error"].items():
        if "cte_err_sd_m" in e:
            print(
                f"  {name:9s} estimator error: cte sd {e['cte_err_sd_m']:.2f} m, "
                f"he sd {e['he_err_sd_deg']:.2f} deg, corr {e['err_corr']:.2f}"
            )
    return 0


def _ads_stats(args: argparse.Namespace, ds) -> int:
    from sim.ads.stats import ads_stats

    st = ads_stats(ds)
    if args.json:
        print(json.dumps(st))
        return 0
    print(
        f"{args.path}: ADS, {st['episodes']} episodes from {st['runs']} runs "
        f"({st['resets']} resets), {st['rows']} steps of {st['dt_s']} s"
    )
    for key, v in (st["vs_study"] or {}).items():
        ok = "within 20%" if v["within_20pct"] else "OUTSIDE 20%"
        print(f"  {key}: {v['ours']:.3f} (study {v['study']}; {100 * v['rel_diff']:+.1f}%, {ok})")
    for name, w in st["by_weather"].items():
        if w["episodes"]:
            print(
                f"  {name:5s}: {w['episodes']} episodes, violation in test part "
                f"{100 * w['frac_cte_violation_test']:.0f}%, steering error sd "
                f"{w['steer_err_sd_deg']:.1f} deg"
            )
    return 0


def _sim(args: argparse.Namespace) -> int:
    if args.conn:
        try:
            from sim.emulator import run
        except ModuleNotFoundError as exc:
            if exc.name != "sim.emulator":
                raise
            from sim.errors import SimError

            raise SimError(
                "the MAVLink emulator is not available in this build (no sim.emulator)"
            ) from None
        return run(args)
    from sim.episode import make_scenario, plot_episode, run_episode

    sc = make_scenario(
        args.seed,
        args.period,
        args.cloud,
        args.start_cte,
        args.start_he,
        args.episode,
        args.scenarios,
    )
    res = run_episode(args.seed, sc, index=args.episode or 0)
    summ = res.summary()
    if args.plot:
        plot_episode(res, args.plot)
        summ["plot"] = args.plot
    if args.json:
        print(json.dumps(summ))
        return 0
    s = summ["scenario"]
    print(
        f"seed {args.seed}: {s['period']}, cloud {s['cloud']}, start cte {s['start_cte_m']} m, "
        f"start he {s['start_he_deg']} deg"
    )
    print(
        f"  duration {summ['duration_s']:.0f} s, max |cte| {summ['max_abs_cte_m']:.2f} m, "
        f"max |he| {summ['max_abs_he_deg']:.2f} deg"
    )
    for key, name in (("cte_violation_s", "cte"), ("he_violation_s", "he")):
        iv = summ[key]
        text = ", ".join(f"{a:.0f}-{b:.0f} s" for a, b in iv) if iv else "none"
        print(f"  {name} violations: {text}")
    if args.plot:
        print(f"  plot: {args.plot}")
    return 0
