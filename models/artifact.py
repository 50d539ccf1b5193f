"""Model artifacts: one file per model holding weights and metadata.

Format (``FORMAT_VERSION``): a ``torch.save`` dict ``{"format", "format_version", "meta",
"state_dict"}`` read back with ``weights_only=True`` (no pickled code). ``meta`` holds the model
kind, hyper-parameters, quantiles, h, cm, dt, feature schema, normalisation statistics, the
training-data fingerprint, the training config, the package version and a SHA-256 of the weights
(so a flipped byte is caught even where the container does not check it).

Every failure to load is an ``ArtifactError`` with one line saying what was expected and found.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import asdict
from pathlib import Path

import torch

from models.api import FeatureSchema, ForecastSpec
from models.config import ModelParams
from models.errors import ArtifactError
from models.layers import ModelDims
from models.registry import build_module
from models.windowing import Normalizer

FORMAT = "companion-forecaster"
FORMAT_VERSION = 1
DEFAULTS_DIR = Path(__file__).resolve().parent / "defaults"
# default:<name> -> the shipped file: the taxiing aircraft's cte and he, the lane-keeping car's.
DEFAULT_FILES = {"cte": "tft_cte.pt", "he": "tft_he.pt", "ads": "tft_ads.pt"}


def _package_version() -> str:
    try:
        from importlib.metadata import version

        return version("companion-monitor")
    except Exception:  # not installed (plain checkout): still loadable
        return "unknown"


def weights_digest(state_dict: dict[str, torch.Tensor]) -> str:
    """SHA-256 over parameter names and bytes, in name order."""
    digest = hashlib.sha256()
    for name in sorted(state_dict):
        digest.update(name.encode())
        digest.update(state_dict[name].detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


def dims_for(spec: ForecastSpec) -> ModelDims:
    s = spec.schema
    return ModelDims(
        spec.context_length,
        spec.horizon,
        tuple(spec.quantiles),
        len(s.past_real),
        tuple(s.static_cat_cardinality),
        len(s.static_real),
    )


def save(forecaster, path: str | Path, extra: dict | None = None) -> Path:
    """Write ``forecaster`` (a ``TorchForecaster``, or a calibrated one: its calibration is
    kept in the metadata) to ``path``; returns the path.

    ``extra`` is merged into the metadata (e.g. training time, dataset seed, a calibration).
    """
    from models.calibration import CalibratedForecaster

    if isinstance(forecaster, CalibratedForecaster):
        extra = {**forecaster.calibration.to_meta_entry(), **(extra or {})}
        forecaster = forecaster.base
    spec: ForecastSpec = forecaster.spec
    state = {k: v.detach().cpu().clone() for k, v in forecaster.module.state_dict().items()}
    meta = dict(forecaster.meta)
    meta.update(extra or {})
    meta.update(
        {
            "kind": spec.kind,
            "target": spec.target,
            "horizon": spec.horizon,
            "context_multiplier": spec.context_multiplier,
            "dt_s": spec.dt_s,
            "quantiles": list(spec.quantiles),
            "schema": asdict(spec.schema),
            "normalizer": forecaster.normalizer.to_dict(),
            "params": asdict(forecaster.params),
            "package_version": _package_version(),
            "weights_sha256": weights_digest(state),
        }
    )
    blob = {"format": FORMAT, "format_version": FORMAT_VERSION, "meta": meta, "state_dict": state}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(blob, tmp)
    tmp.replace(path)
    return path


def resolve(path: str | Path) -> Path:
    """``default:cte`` / ``default:he`` -> the shipped file; anything else -> a Path."""
    text = str(path)
    if text.startswith("default:"):
        target = text.split(":", 1)[1]
        if target not in DEFAULT_FILES:
            raise ArtifactError(
                f"model {text!r}: expected one of {['default:' + k for k in DEFAULT_FILES]}"
            )
        return DEFAULTS_DIR / DEFAULT_FILES[target]
    return Path(path)


def _schema_from(d: dict) -> FeatureSchema:
    return FeatureSchema(
        target=d["target"],
        past_real=tuple(d["past_real"]),
        static_cat=tuple(d["static_cat"]),
        static_cat_cardinality=tuple(d["static_cat_cardinality"]),
        static_real=tuple(d["static_real"]),
    )


def check_schema(found: FeatureSchema, expected: FeatureSchema, where: str) -> None:
    """ArtifactError naming the first field where the artifact's schema differs from the caller's."""
    for name in ("target", "past_real", "static_cat", "static_cat_cardinality", "static_real"):
        a, b = getattr(expected, name), getattr(found, name)
        if a != b:
            raise ArtifactError(
                f"{where}: feature schema mismatch in {name}: live inputs have {a!r}, model was trained on {b!r}"
            )


def load(
    path: str | Path,
    *,
    schema: FeatureSchema | None = None,
    optimised: bool = True,
    n_samples: int | None = None,
    seed: int = 0,
    calibrated: bool = True,
):
    """Read an artifact and return a ready ``TorchForecaster`` (wrapped in a
    ``models.calibration.CalibratedForecaster`` when the artifact carries a calibration and
    ``calibrated``).

    ``schema``: if given, the artifact's feature schema must equal it. ``n_samples`` overrides
    DeepAR's sample paths per window. Raises ArtifactError on any problem.
    """
    from models.runtime import TorchForecaster

    p = resolve(path)
    if not p.is_file():
        raise ArtifactError(f"model file not found: {p}")
    raw = p.read_bytes()
    try:
        blob = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for damaged files
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]
        raise ArtifactError(
            f"{p}: not a readable model file (corrupt or truncated: {first})"
        ) from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ArtifactError(f"{p}: not a companion model file (expected format {FORMAT!r})")
    version = blob.get("format_version")
    if version != FORMAT_VERSION:
        raise ArtifactError(
            f"{p}: model file format version {version!r}, this program reads version {FORMAT_VERSION}"
        )
    try:
        meta, state = blob["meta"], blob["state_dict"]
        spec = ForecastSpec(
            kind=meta["kind"],
            target=meta["target"],
            horizon=int(meta["horizon"]),
            context_multiplier=int(meta["context_multiplier"]),
            dt_s=float(meta["dt_s"]),
            quantiles=tuple(float(q) for q in meta["quantiles"]),
            schema=_schema_from(meta["schema"]),
        )
        normalizer = Normalizer.from_dict(meta["normalizer"])
        params = ModelParams(**meta["params"])
        digest = meta["weights_sha256"]
    except (KeyError, TypeError, ValueError) as exc:
        raise ArtifactError(f"{p}: model metadata incomplete or invalid ({exc!r})") from None
    if weights_digest(state) != digest:
        raise ArtifactError(f"{p}: weights checksum mismatch (file corrupt)")
    if schema is not None:
        check_schema(spec.schema, schema, str(p))
    module = build_module(spec.kind, dims_for(spec), params)
    try:
        module.load_state_dict(state)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0][:160]
        raise ArtifactError(f"{p}: weights do not fit a {spec.kind} model ({first})") from None
    fc = TorchForecaster(
        module,
        spec,
        normalizer,
        optimised=optimised,
        n_samples=n_samples,
        seed=seed,
        meta=meta,
        params=params,
    )
    return _calibrated(fc, meta, p) if calibrated else fc


def _calibrated(fc, meta: dict, p: Path):
    """``fc`` with the split-conformal calibration stored in ``meta`` (models/calibration.py)
    applied, or ``fc`` itself when the artifact has none."""
    from models.calibration import META_KEY, CalibratedForecaster, Calibration
    from models.errors import ModelError

    if META_KEY not in meta:
        return fc
    try:
        return CalibratedForecaster(fc, Calibration.from_meta(meta[META_KEY], fc.spec))
    except ModelError as exc:
        raise ArtifactError(f"{p}: {exc}") from None


def load_default(target: str, **kwargs):
    """The shipped TFT forecaster for ``target`` ("cte" or "he")."""
    if target not in DEFAULT_FILES:
        raise ArtifactError(f"default model target {target!r}: expected 'cte' or 'he'")
    return load(f"default:{target}", **kwargs)
