"""Model artifacts: one file per model holding weights and metadata, readable without torch.

Format ``companion-forecaster`` version 2 (``FORMAT_VERSION``): a NumPy ``.npz`` archive (an
uncompressed ZIP of ``.npy`` arrays, read with ``allow_pickle=False``: no code in the file):

- ``__companion__``: uint8, the UTF-8 JSON header ``{"format": "companion-forecaster",
  "format_version": 2, "meta": {...}}``;
- ``w/<name>``: one array per weight or buffer of the model's state dict, under its torch name
  (float32 weights, int64 buffers such as category offsets).

``meta`` holds the model kind, target, horizon, context multiplier, dt, quantiles, feature
schema, normalisation statistics, hyper-parameters (``params``), the training-data
fingerprint and config, the package version and ``weights_sha256``: SHA-256 over the weight
names and bytes in name order (the ZIP's CRC catches a flipped byte too; the digest also
catches a weight renamed or swapped). Version 1 was a ``torch.save`` pickle of the same
metadata and state dict; ``companion model convert OLD.pt NEW.npz`` (needs torch) rewrites one
as version 2 with the same weights and digest.

``load`` returns a :class:`models.inference.NumpyForecaster` (no torch); ``load_torch`` a
``models.runtime.TorchForecaster`` around the torch module (training, tests). Every failure to
load is an ``ArtifactError`` with one line saying what was expected and found.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import zipfile
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path

import numpy as np

from models.api import FeatureSchema, ForecastSpec
from models.config import ModelParams
from models.errors import ArtifactError
from models.inference import dims_for  # noqa: F401 - re-exported: artifact.dims_for(spec)
from models.windowing import Normalizer

FORMAT = "companion-forecaster"
FORMAT_VERSION = 2
HEADER = "__companion__"
WEIGHTS = "w/"
DEFAULTS_DIR = Path(__file__).resolve().parent / "defaults"
DEFAULT_FILES = {"cte": "tft_cte.npz", "he": "tft_he.npz"}
SUFFIX = ".npz"


def _package_version() -> str:
    try:
        from importlib.metadata import version

        return version("companion-monitor")
    except Exception:  # not installed (plain checkout): still loadable
        return "unknown"


def weights_digest(state: Mapping[str, np.ndarray]) -> str:
    """SHA-256 over parameter names and bytes, in name order (equal for a torch state dict's
    tensors and their NumPy arrays: the same bytes)."""
    digest = hashlib.sha256()
    for name in sorted(state):
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(state[name]).tobytes())
    return digest.hexdigest()


def _meta_for(forecaster, state: Mapping[str, np.ndarray], extra: dict | None) -> dict:
    spec: ForecastSpec = forecaster.spec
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
    return meta


def write(path: str | Path, meta: dict, state: Mapping[str, np.ndarray]) -> Path:
    """Write a version-2 artifact (atomically: a temporary file, then renamed)."""
    header = {"format": FORMAT, "format_version": FORMAT_VERSION, "meta": meta}
    arrays = {HEADER: np.frombuffer(json.dumps(header).encode(), np.uint8)}
    for name, value in state.items():
        arrays[WEIGHTS + name] = np.ascontiguousarray(value)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
    tmp.replace(path)
    return path


def save(forecaster, path: str | Path, extra: dict | None = None) -> Path:
    """Write ``forecaster`` (a TorchForecaster or NumpyForecaster: anything with ``spec``,
    ``normalizer``, ``params``, ``meta`` and ``state``, the weights as NumPy arrays by
    state-dict name) to ``path`` (by convention ``.npz``); returns the path.

    ``extra`` is merged into the metadata (e.g. training time, dataset seed, calibration). A
    ``models.calibration.CalibratedForecaster`` is saved as its base with its calibration.
    """
    from models.calibration import CalibratedForecaster

    if isinstance(forecaster, CalibratedForecaster):
        extra = {**forecaster.calibration.to_meta_entry(), **(extra or {})}
        forecaster = forecaster.base
    state = {k: np.ascontiguousarray(v) for k, v in forecaster.state.items()}
    return write(path, _meta_for(forecaster, state, extra), state)


def resolve(path: str | Path) -> Path:
    """``default:cte`` / ``default:he`` -> the shipped file; anything else -> a Path."""
    text = str(path)
    if text.startswith("default:"):
        target = text.split(":", 1)[1]
        if target not in DEFAULT_FILES:
            raise ArtifactError(f"model {text!r}: expected default:cte or default:he")
        return DEFAULTS_DIR / DEFAULT_FILES[target]
    return Path(path)


def _first_line(exc: BaseException) -> str:
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]


_NPY_MAGIC = b"\x93NUMPY"
_DESCR = re.compile(r"'descr':\s*'([^']+)'")
_FORTRAN = re.compile(r"'fortran_order':\s*(True|False)")
_SHAPE = re.compile(r"'shape':\s*\(([^)]*)\)")


def _npy(data: bytes) -> np.ndarray:
    """One .npy member (format 1.0 to 3.0) as a writable array; ValueError unless it is a
    plain numeric array. The header is parsed by pattern, not evaluated: numpy's own reader
    compiles every header (ast.literal_eval), 0.1 s of start-up for the two shipped models."""
    if data[:6] != _NPY_MAGIC:
        raise ValueError("not a .npy array")
    if data[6] == 1:
        n, off = int.from_bytes(data[8:10], "little"), 10
    elif data[6] in (2, 3):
        n, off = int.from_bytes(data[8:12], "little"), 12
    else:
        raise ValueError(f".npy format version {data[6]}")
    header = data[off : off + n].decode("latin1")
    descr, fortran, shape = _DESCR.search(header), _FORTRAN.search(header), _SHAPE.search(header)
    if not (descr and fortran and shape):
        raise ValueError(f"unreadable .npy header {header[:60]!r}")
    dtype = np.dtype(descr.group(1))
    if dtype.hasobject:
        raise ValueError("object arrays are not allowed")
    dims = tuple(int(x) for x in shape.group(1).split(",") if x.strip())
    count = int(np.prod(dims, dtype=np.int64))
    flat = np.frombuffer(bytearray(data[off + n :]), dtype=dtype, count=count)
    return flat.reshape(dims, order="F" if fortran.group(1) == "True" else "C")


def _members(raw: bytes, p: Path) -> dict[str, bytes]:
    """The archive's members by name (CRC-checked); ArtifactError if it is no ZIP."""
    try:
        with zipfile.ZipFile(io.BytesIO(raw)) as zf:
            return {name: zf.read(name) for name in zf.namelist()}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise ArtifactError(
            f"{p}: not a readable model file (corrupt or truncated: {_first_line(exc)})"
        ) from None


def read(path: str | Path) -> tuple[dict, dict[str, np.ndarray]]:
    """(meta, state) of a version-2 artifact, digest checked; ArtifactError otherwise."""
    p = resolve(path)
    if not p.is_file():
        raise ArtifactError(f"model file not found: {p}")
    members = _members(p.read_bytes(), p)
    if HEADER + ".npy" not in members:
        if any(n.endswith("data.pkl") for n in members):
            raise ArtifactError(
                f"{p}: a torch model file (format version 1); this program reads version "
                f"{FORMAT_VERSION}: convert it with `companion model convert {p} NEW.npz`"
            )
        raise ArtifactError(f"{p}: not a companion model file (expected format {FORMAT!r})")
    try:
        header = json.loads(_npy(members[HEADER + ".npy"]).tobytes().decode())
        state = {
            name[len(WEIGHTS) : -len(".npy")]: _npy(data)
            for name, data in members.items()
            if name.startswith(WEIGHTS) and name.endswith(".npy")
        }
    except (ValueError, UnicodeDecodeError) as exc:
        raise ArtifactError(
            f"{p}: not a readable model file (corrupt or truncated: {_first_line(exc)})"
        ) from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ArtifactError(f"{p}: not a companion model file (expected format {FORMAT!r})")
    version = header.get("format_version")
    if version != FORMAT_VERSION:
        raise ArtifactError(
            f"{p}: model file format version {version!r}, this program reads version {FORMAT_VERSION}"
        )
    meta = header.get("meta")
    if not isinstance(meta, dict) or "weights_sha256" not in meta:
        raise ArtifactError(f"{p}: model metadata incomplete or invalid (no weights_sha256)")
    if weights_digest(state) != meta["weights_sha256"]:
        raise ArtifactError(f"{p}: weights checksum mismatch (file corrupt)")
    return meta, state


def read_meta(path: str | Path) -> dict:
    """The metadata of an artifact (checked as ``load`` checks it)."""
    return read(path)[0]


def _schema_from(d: dict) -> FeatureSchema:
    return FeatureSchema(
        target=d["target"],
        past_real=tuple(d["past_real"]),
        static_cat=tuple(d["static_cat"]),
        static_cat_cardinality=tuple(d["static_cat_cardinality"]),
        static_real=tuple(d["static_real"]),
    )


def spec_of(meta: dict, where: str) -> tuple[ForecastSpec, Normalizer, ModelParams]:
    """The forecast spec, normaliser and hyper-parameters an artifact's metadata describes."""
    try:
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
    except (KeyError, TypeError, ValueError) as exc:
        raise ArtifactError(f"{where}: model metadata incomplete or invalid ({exc!r})") from None
    from models.inference import PLAIN

    if spec.kind not in PLAIN:
        raise ArtifactError(f"{where}: model kind {spec.kind!r}: expected one of {sorted(PLAIN)}")
    return spec, normalizer, params


def check_schema(found: FeatureSchema, expected: FeatureSchema, where: str) -> None:
    """ArtifactError naming the first field where the artifact's schema differs from the caller's."""
    for name in ("target", "past_real", "static_cat", "static_cat_cardinality", "static_real"):
        a, b = getattr(expected, name), getattr(found, name)
        if a != b:
            raise ArtifactError(
                f"{where}: feature schema mismatch in {name}: live inputs have {a!r}, model was trained on {b!r}"
            )


class _Tracked(dict):
    """A state dict that remembers which names were read (every weight must be used)."""

    def __init__(self, state) -> None:
        super().__init__(state)
        self.used: set[str] = set()

    def __getitem__(self, key):
        self.used.add(key)
        return super().__getitem__(key)


def load(
    path: str | Path,
    *,
    schema: FeatureSchema | None = None,
    optimised: bool = True,
    n_samples: int | None = None,
    seed: int = 0,
    calibrated: bool = True,
):
    """Read an artifact and return a ready ``NumpyForecaster`` (no torch), wrapped in a
    ``models.calibration.CalibratedForecaster`` when the artifact carries a calibration and
    ``calibrated``.

    ``schema``: if given, the artifact's feature schema must equal it. ``n_samples`` overrides
    DeepAR's sample paths per window. Raises ArtifactError on any problem: the weights must be
    exactly those of a model of the artifact's kind and sizes, and it must forecast.
    """
    from models.inference import NumpyForecaster, example_inputs

    p = resolve(path)
    meta, state = read(p)
    spec, normalizer, params = spec_of(meta, str(p))
    if schema is not None:
        check_schema(spec.schema, schema, str(p))
    tracked = _Tracked(state)
    try:
        fc = NumpyForecaster(
            tracked,
            spec,
            normalizer,
            params,
            optimised=False,
            n_samples=n_samples,
            seed=seed,
            meta=meta,
            name=str(p),
        )
        y, past, cat, real = (x.astype(np.float32) for x in example_inputs(spec, 1))
        out = fc._run_plain(y, past, cat.astype(np.int64), real)
        ok = out.shape == (1, *fc.out_shape) and bool(np.all(np.isfinite(out)))
    except (KeyError, ValueError, IndexError) as exc:
        raise ArtifactError(
            f"{p}: weights do not fit a {spec.kind} model ({_first_line(exc)})"
        ) from None
    if not ok:
        raise ArtifactError(f"{p}: weights do not fit a {spec.kind} model (output {out.shape})")
    unused = sorted(set(state) - tracked.used)
    if unused:
        raise ArtifactError(
            f"{p}: weights do not fit a {spec.kind} model (unexpected {', '.join(unused[:3])})"
        )
    fc.state = state
    fc.reseed()
    if optimised:
        fc.use_optimised()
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


def load_torch(
    path: str | Path, *, n_samples: int | None = None, seed: int = 0, calibrated: bool = False
):
    """The artifact as a ``models.runtime.TorchForecaster`` (needs torch): the torch module
    with these weights, for training-side work and for comparing against torch (raw
    quantiles unless ``calibrated``)."""
    import torch

    from models.registry import build_module
    from models.runtime import TorchForecaster

    p = resolve(path)
    meta, state = read(p)
    spec, normalizer, params = spec_of(meta, str(p))
    module = build_module(spec.kind, dims_for(spec), params)
    try:
        module.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in state.items()})
    except RuntimeError as exc:
        raise ArtifactError(
            f"{p}: weights do not fit a {spec.kind} model ({_first_line(exc)})"
        ) from None
    fc = TorchForecaster(
        module, spec, normalizer, n_samples=n_samples, seed=seed, meta=meta, params=params
    )
    return _calibrated(fc, meta, p) if calibrated else fc


def convert(src: str | Path, dst: str | Path) -> Path:
    """Rewrite a version-1 (torch pickle) artifact as version 2: the same metadata, weights
    and digest, plus ``converted_from``. Needs torch; ArtifactError on anything else."""
    try:
        import torch
    except ImportError:
        raise ArtifactError(
            "converting a version-1 model file needs torch: pip install 'companion-monitor[train]'"
        ) from None
    src = Path(src)
    if not src.is_file():
        raise ArtifactError(f"model file not found: {src}")
    try:
        blob = torch.load(io.BytesIO(src.read_bytes()), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for damaged files
        raise ArtifactError(
            f"{src}: not a readable model file (corrupt or truncated: {_first_line(exc)})"
        ) from None
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ArtifactError(f"{src}: not a companion model file (expected format {FORMAT!r})")
    if blob.get("format_version") != 1:
        raise ArtifactError(
            f"{src}: model file format version {blob.get('format_version')!r}, convert reads version 1"
        )
    try:
        meta = dict(blob["meta"])
        state = {k: v.detach().cpu().contiguous().numpy() for k, v in blob["state_dict"].items()}
    except (KeyError, TypeError, AttributeError) as exc:
        raise ArtifactError(f"{src}: model metadata incomplete or invalid ({exc!r})") from None
    if weights_digest(state) != meta.get("weights_sha256"):
        raise ArtifactError(f"{src}: weights checksum mismatch (file corrupt)")
    meta["converted_from"] = {"format_version": 1, "file": src.name}
    spec_of(meta, str(src))
    return write(dst, meta, state)
