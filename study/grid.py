"""Study configuration (configs/study_*.yaml) to typed objects, and the trial lists it implies.

A study has two stages. Stage ``hp``: every hyper-parameter candidate of every (model,
requirement[, window]) is trained on the training part and scored on the validation part,
``runs_per_candidate`` times. Stage ``final``: the best candidate is retrained on training +
validation and scored on the test part, ``repetitions`` times, for every window configuration.
Each trial is independent, has a stable id and a seed derived from the study seed and its id.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from study.errors import StudyConfigError

MODELS = ("tft", "mqcnn", "seq2seq", "deepar")
TARGETS = ("cte", "he")
STRATEGIES = ("grid", "random", "none")
BACKENDS = ("local", "ray")

HParams = tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class DatasetSpec:
    """Either an existing dataset ``path`` or a dataset generated into the study folder."""

    path: str | None = None
    scenarios: int | None = None
    seed: int | None = None


@dataclass(frozen=True)
class HPSearch:
    """Hyper-parameter search. ``space[model]`` holds (name, candidate values) pairs, the common
    ones (learning rate, gradient clip, batch size) included. ``fixed[model]`` is used with
    strategy ``none``. ``per_window``: tune each window configuration separately, otherwise tune
    at the reference window and reuse the choice for every window (as the paper does)."""

    strategy: str = "none"
    candidates: int = 0
    runs_per_candidate: int = 5
    per_window: bool = False
    space: tuple[tuple[str, tuple[tuple[str, tuple[Any, ...]], ...]], ...] = ()
    fixed: tuple[tuple[str, HParams], ...] = ()

    def space_for(self, model: str) -> tuple[tuple[str, tuple[Any, ...]], ...]:
        return dict(self.space).get(model, ())

    def fixed_for(self, model: str) -> HParams:
        return dict(self.fixed).get(model, ())


@dataclass(frozen=True)
class StudyConfig:
    """A whole study. ``training`` holds TrainConfig overrides shared by every trial (epochs,
    size limits); ``reference`` is the (h, cm) window of the RQ1/RQ2 tables."""

    name: str
    dataset: DatasetSpec
    models: tuple[str, ...]
    targets: tuple[str, ...]
    horizons: tuple[int, ...]
    context_multipliers: tuple[int, ...]
    reference: tuple[int, int]
    repetitions: int
    seed: int
    hpsearch: HPSearch
    training: HParams = ()
    rq3_quantile: float = 0.995
    latency_windows: int = 200
    device: str = "cpu"
    refit: bool = False
    eval_max_episodes: int | None = None
    source: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def windows(self) -> tuple[tuple[int, int], ...]:
        return tuple((h, cm) for h in self.horizons for cm in self.context_multipliers)


@dataclass(frozen=True)
class Trial:
    """One training run and its evaluation. ``candidate`` is -1 in the final stage."""

    stage: str
    model: str
    target: str
    horizon: int
    context_multiplier: int
    candidate: int
    run: int
    seed: int
    hparams: HParams
    training: HParams = ()

    @property
    def trial_id(self) -> str:
        cand = f"c{self.candidate}" if self.candidate >= 0 else "best"
        return (
            f"{self.stage}-{self.model}-{self.target}-h{self.horizon}"
            f"-cm{self.context_multiplier}-{cand}-r{self.run}"
        )

    def fingerprint(self) -> str:
        """Hash of everything that determines the result: a changed config re-runs the trial."""
        blob = json.dumps(asdict(self), sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


def derive_seed(study_seed: int, *parts: object) -> int:
    """Stable 31-bit seed from the study seed and a trial's identity (not Python's hash())."""
    blob = json.dumps([study_seed, *[str(p) for p in parts]]).encode()
    return int.from_bytes(hashlib.sha256(blob).digest()[:4], "big") & 0x7FFFFFFF


# --- YAML -> StudyConfig -------------------------------------------------------------------


def _need(d: dict, key: str, where: str) -> Any:
    if key not in d:
        raise StudyConfigError(f"{where}: missing key '{key}'")
    return d[key]


def _int_list(value: Any, key: str, minimum: int = 1) -> tuple[int, ...]:
    if not isinstance(value, list) or not value:
        raise StudyConfigError(f"{key}: expected a non-empty list of integers, found {value!r}")
    for v in value:
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            raise StudyConfigError(f"{key}: expected integers >= {minimum}, found {v!r}")
    return tuple(value)


def _choice_list(value: Any, key: str, allowed: tuple[str, ...]) -> tuple[str, ...]:
    if not isinstance(value, list) or not value:
        raise StudyConfigError(
            f"{key}: expected a non-empty list from {list(allowed)}, found {value!r}"
        )
    for v in value:
        if v not in allowed:
            raise StudyConfigError(f"{key}: expected one of {list(allowed)}, found {v!r}")
    return tuple(value)


def _scalar_map(value: Any, key: str) -> HParams:
    if value is None:
        return ()
    if not isinstance(value, dict):
        raise StudyConfigError(f"{key}: expected a mapping, found {value!r}")
    for k, v in value.items():
        if isinstance(v, list | dict):
            raise StudyConfigError(f"{key}.{k}: expected a single value, found {v!r}")
    return tuple(sorted(value.items()))


def _space(raw: Any, models: tuple[str, ...]) -> tuple:
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise StudyConfigError(f"hpsearch.space: expected a mapping, found {raw!r}")
    unknown = [k for k in raw if k not in (*MODELS, "common")]
    if unknown:
        raise StudyConfigError(
            f"hpsearch.space: unknown model(s) {unknown}; expected common or {list(MODELS)}"
        )
    common = raw.get("common") or {}
    out = []
    for model in models:
        merged = {**common, **(raw.get(model) or {})}
        pairs = []
        for name, values in sorted(merged.items()):
            if not isinstance(values, list) or not values:
                raise StudyConfigError(
                    f"hpsearch.space.{model}.{name}: expected a non-empty list of values, found {values!r}"
                )
            pairs.append((name, tuple(values)))
        out.append((model, tuple(pairs)))
    return tuple(out)


def parse_config(raw: Any, source: str = "<config>") -> StudyConfig:
    """Validate a parsed YAML mapping; StudyConfigError names the key, value and expectation."""
    if not isinstance(raw, dict):
        raise StudyConfigError(f"{source}: expected a mapping at the top level")
    known = {
        "name", "dataset", "models", "targets", "horizons", "context_multipliers", "reference",
        "repetitions", "seed", "hpsearch", "training", "rq3_quantile", "latency_windows", "device",
        "refit", "eval_max_episodes",
    }  # fmt: skip
    unknown = sorted(set(raw) - known)
    if unknown:
        raise StudyConfigError(
            f"{source}: unknown key(s) {unknown}; expected some of {sorted(known)}"
        )

    ds_raw = _need(raw, "dataset", source)
    if not isinstance(ds_raw, dict) or ("path" in ds_raw) == ("generate" in ds_raw):
        raise StudyConfigError(
            f"dataset: expected exactly one of 'path' or 'generate: {{scenarios, seed}}', found {ds_raw!r}"
        )
    if "path" in ds_raw:
        dataset = DatasetSpec(path=str(ds_raw["path"]))
    else:
        gen = ds_raw["generate"] or {}
        n = gen.get("scenarios")
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise StudyConfigError(
                f"dataset.generate.scenarios: expected an integer >= 2, found {n!r}"
            )
        s = gen.get("seed", 0)
        if isinstance(s, bool) or not isinstance(s, int):
            raise StudyConfigError(f"dataset.generate.seed: expected an integer, found {s!r}")
        dataset = DatasetSpec(scenarios=n, seed=s)

    models = _choice_list(_need(raw, "models", source), "models", MODELS)
    targets = _choice_list(_need(raw, "targets", source), "targets", TARGETS)
    horizons = _int_list(_need(raw, "horizons", source), "horizons")
    cms = _int_list(_need(raw, "context_multipliers", source), "context_multipliers")
    # Default: the paper's practical window (h=3, cm=3) when it is in the grid.
    default_ref = {"h": 3 if 3 in horizons else horizons[0], "cm": 3 if 3 in cms else cms[0]}
    ref = raw.get("reference", default_ref)
    if not isinstance(ref, dict) or set(ref) != {"h", "cm"}:
        raise StudyConfigError(f"reference: expected {{h: H, cm: CM}}, found {ref!r}")
    reference = (ref["h"], ref["cm"])
    if ref["h"] not in horizons or ref["cm"] not in cms:
        raise StudyConfigError(
            f"reference: expected h in {list(horizons)} and cm in {list(cms)}, found {ref!r}"
        )
    reps = raw.get("repetitions", 30)
    if isinstance(reps, bool) or not isinstance(reps, int) or reps < 1:
        raise StudyConfigError(f"repetitions: expected an integer >= 1, found {reps!r}")
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise StudyConfigError(f"seed: expected an integer, found {seed!r}")

    hs = raw.get("hpsearch") or {}
    if not isinstance(hs, dict):
        raise StudyConfigError(f"hpsearch: expected a mapping, found {hs!r}")
    strategy = hs.get("strategy", "none")
    if strategy not in STRATEGIES:
        raise StudyConfigError(
            f"hpsearch.strategy: expected one of {list(STRATEGIES)}, found {strategy!r}"
        )
    candidates = hs.get("candidates", 0)
    if strategy == "random" and (
        isinstance(candidates, bool) or not isinstance(candidates, int) or candidates < 1
    ):
        raise StudyConfigError(
            f"hpsearch.candidates: expected an integer >= 1 with strategy random, found {candidates!r}"
        )
    runs = hs.get("runs_per_candidate", 5)
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise StudyConfigError(
            f"hpsearch.runs_per_candidate: expected an integer >= 1, found {runs!r}"
        )
    fixed_raw = hs.get("fixed") or {}
    if not isinstance(fixed_raw, dict):
        raise StudyConfigError(
            f"hpsearch.fixed: expected a mapping model -> values, found {fixed_raw!r}"
        )
    fixed = tuple(
        (m, _scalar_map(fixed_raw.get(m), f"hpsearch.fixed.{m}")) for m in models if m in fixed_raw
    )
    hpsearch = HPSearch(
        strategy=strategy,
        candidates=int(candidates or 0),
        runs_per_candidate=runs,
        per_window=bool(hs.get("per_window", False)),
        space=_space(hs.get("space"), models),
        fixed=fixed,
    )

    q = raw.get("rq3_quantile", 0.995)
    if not isinstance(q, float) or not 0.5 <= q < 1.0:
        raise StudyConfigError(f"rq3_quantile: expected a quantile in [0.5, 1), found {q!r}")
    lat = raw.get("latency_windows", 200)
    if isinstance(lat, bool) or not isinstance(lat, int) or lat < 1:
        raise StudyConfigError(f"latency_windows: expected an integer >= 1, found {lat!r}")
    device = raw.get("device", "cpu")
    if device not in ("cpu", "cuda", "auto"):
        raise StudyConfigError(f"device: expected cpu, cuda or auto, found {device!r}")
    refit = raw.get("refit", False)
    if not isinstance(refit, bool):
        raise StudyConfigError(f"refit: expected true or false, found {refit!r}")
    n_ep = raw.get("eval_max_episodes")
    if n_ep is not None and (isinstance(n_ep, bool) or not isinstance(n_ep, int) or n_ep < 1):
        raise StudyConfigError(
            f"eval_max_episodes: expected an integer >= 1 or null, found {n_ep!r}"
        )
    return StudyConfig(
        name=str(raw.get("name", Path(source).stem)),
        dataset=dataset,
        models=models,
        targets=targets,
        horizons=horizons,
        context_multipliers=cms,
        reference=reference,
        repetitions=reps,
        seed=seed,
        hpsearch=hpsearch,
        training=_scalar_map(raw.get("training"), "training"),
        rq3_quantile=q,
        latency_windows=lat,
        device=device,
        refit=refit,
        eval_max_episodes=n_ep,
        source=raw,
    )


def load_config(path: str | Path) -> StudyConfig:
    """Read and validate a study YAML file."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise StudyConfigError(f"study config not found: {path}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise StudyConfigError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    return parse_config(raw, str(path))


# --- trial lists ---------------------------------------------------------------------------


def tuning_windows(config: StudyConfig) -> tuple[tuple[int, int], ...]:
    """Windows at which hyper-parameters are tuned."""
    return config.windows if config.hpsearch.per_window else (config.reference,)


def hp_trials(config: StudyConfig, candidates: dict[str, list[HParams]]) -> list[Trial]:
    """Stage ``hp``: every candidate of ``candidates[model]`` x run, per target and tuning window."""
    out = []
    for model in config.models:
        for target in config.targets:
            for h, cm in tuning_windows(config):
                for ci, hp in enumerate(candidates.get(model, [])):
                    for run in range(config.hpsearch.runs_per_candidate):
                        seed = derive_seed(config.seed, "hp", model, target, h, cm, ci, run)
                        out.append(
                            Trial("hp", model, target, h, cm, ci, run, seed, hp, config.training)
                        )
    return out


def final_trials(
    config: StudyConfig,
    best: dict[tuple[str, str, int, int], HParams],
    refit_epochs: dict[tuple[str, str, int, int], int] | None = None,
) -> list[Trial]:
    """Stage ``final``: ``repetitions`` runs per (model, target, window) with the chosen
    hyper-parameters; ``best`` is keyed by (model, target, h, cm) of the tuning window.

    With ``config.refit`` each trial's training overrides add ``fit_on_train_val=True`` and
    ``epochs=refit_epochs[key]`` (the tuning group's best epoch; no validation is left for early
    stopping); a group missing from ``refit_epochs`` keeps ``training.epochs``."""
    out = []
    for model in config.models:
        for target in config.targets:
            for h, cm in config.windows:
                key = (model, target, h, cm) if config.hpsearch.per_window else (
                    model, target, *config.reference
                )  # fmt: skip
                hp = best[key]
                training = config.training
                if config.refit:
                    over = {"fit_on_train_val": True}
                    if refit_epochs and key in refit_epochs:
                        over["epochs"] = int(refit_epochs[key])
                    training = tuple(sorted({**dict(config.training), **over}.items()))
                for rep in range(config.repetitions):
                    seed = derive_seed(config.seed, "final", model, target, h, cm, rep)
                    out.append(Trial("final", model, target, h, cm, -1, rep, seed, hp, training))
    return out
