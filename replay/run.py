"""``companion replay`` orchestration: config, models, every file replayed, reports written."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path

from companion.config import MonitorConfig, default_config, load_config
from companion.decisions import Requirement
from models.api import Forecaster
from replay.errors import ReplayError

_TARGETS = {
    "cte": Requirement.CTE,
    "y_cte_m": Requirement.CTE,
    "he": Requirement.HE,
    "y_he_deg": Requirement.HE,
}


def replay_config(path: str | None, quantile: float | None) -> MonitorConfig:
    """The effective config: the YAML (or defaults) with the command-line overrides applied."""
    cfg = load_config(path) if path else default_config()
    if quantile is not None:
        from companion.config import quantile_level

        quantile = quantile_level(quantile, "--quantile")  # ConfigError: one line, status 2
        own = {  # --quantile is every requirement's decision quantile
            r.value: dataclasses.replace(
                cfg.requirement(r),
                policy=None
                if cfg.requirement(r).policy is None
                else dataclasses.replace(cfg.requirement(r).policy, quantile=quantile),
            )
            for r in Requirement
        }
        cfg = dataclasses.replace(
            cfg, policy=dataclasses.replace(cfg.policy, quantile=quantile), **own
        )
    return cfg


def load_model(spec: str) -> Forecaster:
    """One forecaster from a path, ``default:<r>``, or ``analytic:<r>`` (test-only)."""
    if spec.startswith("analytic:"):
        from companion.testing_forecaster import TrendForecaster

        target = spec.split(":", 1)[1]
        if target not in ("cte", "he"):
            raise ReplayError(f"--model {spec}: expected analytic:cte or analytic:he")
        return TrendForecaster(target, min_sigma=0.15 if target == "cte" else 0.3)
    try:
        from models import load
    except ImportError:
        raise ReplayError(
            f"--model {spec}: the models package has no load() yet; use analytic:cte/he"
        ) from None
    return load(spec)


def requirement_of(f: Forecaster) -> Requirement:
    target = f.spec.target if f.spec.target in _TARGETS else f.spec.schema.target
    if target not in _TARGETS:
        raise ReplayError(f"model target {target!r}: expected cte or he")
    return _TARGETS[target]


def load_forecasters(
    cfg: MonitorConfig, model_args: Sequence[str] | None
) -> dict[Requirement, Forecaster]:
    """Forecasters for the enabled requirements: ``--model`` ones by target, else the config's."""
    out: dict[Requirement, Forecaster] = {}
    for spec in model_args or ():
        f = load_model(spec)
        req = requirement_of(f)
        if req in out:
            raise ReplayError(f"--model {spec}: a second model for requirement {req.value}")
        out[req] = f
    for req in cfg.enabled_requirements:
        if req not in out:
            out[req] = load_model(cfg.requirement(req).model)
    from companion.config import quantile_level

    for req, f in out.items():  # a model with other levels: refused here, not disabled quietly
        key = f"{req.value} decision quantile (model {f.spec.kind})"
        quantile_level(cfg.policy_for(req).quantile, key, tuple(f.spec.quantiles))
    return out


def _unique_dirs(files: Sequence[str], root: Path) -> list[Path]:
    seen: dict[str, int] = {}
    out = []
    for f in files:
        stem = Path(f).stem or "log"
        n = seen.get(stem, 0)
        seen[stem] = n + 1
        out.append(root / (stem if n == 0 else f"{stem}-{n}"))
    return out


def write_file_report(
    d: Path, run, summary: dict, cfg: MonitorConfig, forecasters: Mapping
) -> None:
    """summary.json, timeline.png, monitor.mcap and config.yaml of one replayed file."""
    from replay.mcap_out import write_monitor_mcap
    from replay.plot import plot_timeline
    from replay.report import write_config, write_json

    d.mkdir(parents=True, exist_ok=True)
    thresholds = {r.value: cfg.requirement(r).threshold for r in Requirement}
    write_json(d / "summary.json", summary)
    write_config(d / "config.yaml", cfg)
    write_monitor_mcap(d / "monitor.mcap", run.cycles, run.truth, thresholds)
    reqs = [r for r in cfg.enabled_requirements if r in forecasters]
    plot_timeline(d / "timeline.png", run, reqs, thresholds)


def run_replay(
    files: Sequence[str],
    cfg: MonitorConfig,
    forecasters: Mapping[Requirement, Forecaster],
    report: str | None = None,
    speed: float | None = None,
    progress: bool | None = None,
) -> dict:
    """Replay every file; write the reports when ``report`` is a folder. Returns the summary
    (the file's own for one file, the aggregate for several)."""
    from replay.driver import replay_file
    from replay.report import aggregate, summarize, write_config, write_json

    if not files:
        raise ReplayError("no log file given")
    root = Path(report) if report else None
    dirs = _unique_dirs(files, root) if root is not None and len(files) > 1 else None
    summaries = []
    for i, f in enumerate(files):
        run = replay_file(f, cfg, forecasters, speed=speed, progress=progress)
        s = summarize(run, cfg, forecasters)
        summaries.append(s)
        if root is not None:
            write_file_report(dirs[i] if dirs else root, run, s, cfg, forecasters)
    if len(summaries) == 1:
        return summaries[0]
    agg = aggregate(summaries, cfg)
    if root is not None:
        agg["reports"] = [str(d) for d in dirs]
        write_json(root / "summary.json", agg)
        write_config(root / "config.yaml", cfg)
    return agg
