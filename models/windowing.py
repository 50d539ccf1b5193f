"""One windowing for training, validation and test: per-series time split, rolling windows.

Each episode of n steps is split in time into train [0, a), validation [a, b) and test [b, n)
with a = round(0.7 n), b = round(0.8 n) (the study's 70/10/20). A window with origin t (the last
observed step) has context t-k+1..t and targets t+1..t+h.

- train windows lie wholly inside the train part;
- validation / test windows have all targets inside their part; their context may reach back
  into earlier parts (that is the past, so no look-ahead), which is how the monitor sees it;
- stride 1 everywhere: the test part is scored with rolling windows (rolling-horizon
  out-of-sample testing).

Normalisation (z-score) is fitted on the train part only; see :class:`Normalizer`.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from enum import Enum

import numpy as np

from models.api import DERIVED_PAST_REAL, FeatureSchema, WindowBatch, toward_edge
from models.errors import ModelError

SPLIT_FRACTIONS: tuple[float, float, float] = (0.7, 0.1, 0.2)


class Part(Enum):
    TRAIN = "train"
    VAL = "val"
    TEST = "test"


def split_bounds(n: int) -> tuple[int, int]:
    """(a, b): train is [0, a), validation [a, b), test [b, n) for an episode of ``n`` steps."""
    a = int(round(SPLIT_FRACTIONS[0] * n))
    b = int(round((SPLIT_FRACTIONS[0] + SPLIT_FRACTIONS[1]) * n))
    return a, b


@dataclass(frozen=True)
class WindowArrays:
    """Windows in schema units (unnormalised), N of them, ordered by (episode, origin).

    - ``y_past`` (N, k) float32, ``past_real`` (N, k, P) float32, ``static_cat`` (N, C) int64,
      ``static_real`` (N, S) float32: the model inputs;
    - ``y_future`` (N, h) float32: the actual safety metric at t+1..t+h;
    - ``episode`` (N,) int64, ``origin`` (N,) int64: episode id and step index t in the episode.
    """

    y_past: np.ndarray
    past_real: np.ndarray
    static_cat: np.ndarray
    static_real: np.ndarray
    y_future: np.ndarray
    episode: np.ndarray
    origin: np.ndarray

    def __len__(self) -> int:
        return int(self.y_past.shape[0])

    def batch(self, idx: np.ndarray | slice | None = None) -> WindowBatch:
        sel = slice(None) if idx is None else idx
        return WindowBatch(
            self.y_past[sel], self.past_real[sel], self.static_cat[sel], self.static_real[sel]
        )

    def subset(self, idx: np.ndarray) -> WindowArrays:
        return WindowArrays(*(getattr(self, f)[idx] for f in self.__dataclass_fields__))

    def with_y_past(self, y_past: np.ndarray) -> WindowArrays:
        """A copy whose past safety metric is replaced (e.g. by a noisy, fused estimate)."""
        return WindowArrays(
            y_past.astype(np.float32),
            self.past_real,
            self.static_cat,
            self.static_real,
            self.y_future,
            self.episode,
            self.origin,
        )


def _origins(n: int, k: int, h: int, part: Part) -> np.ndarray:
    a, b = split_bounds(n)
    if part is Part.TRAIN:
        lo, hi = k - 1, a - h - 1  # context from 0, targets up to a-1
    elif part is Part.VAL:
        lo, hi = max(k - 1, a - 1), b - h - 1
    else:
        lo, hi = max(k - 1, b - 1), n - h - 1
    return np.arange(lo, hi + 1, dtype=np.int64) if hi >= lo else np.zeros(0, np.int64)


def _column(cols: dict, name: str) -> np.ndarray:
    """A dataset column, or a derived past input computed from its columns."""
    if name in cols:
        return cols[name]
    if name in DERIVED_PAST_REAL:
        needs = DERIVED_PAST_REAL[name]  # (value column, orienting column)
        missing = [c for c in needs if c not in cols]
        if not missing:
            return toward_edge(cols[needs[0]], cols[needs[1]])
        raise ModelError(f"dataset has no column {missing[0]!r} needed for the input {name!r}")
    raise ModelError(f"dataset has no column {name!r} required by the feature schema")


def make_windows(dataset, schema: FeatureSchema, k: int, h: int, part: Part) -> WindowArrays:
    """All stride-1 windows of ``part`` in ``dataset`` (a ``models.dataset.Dataset``)."""
    cols = dataset.columns
    for name in (schema.target, *schema.static_cat, *schema.static_real):
        if name not in cols:
            raise ModelError(f"dataset has no column {name!r} required by the feature schema")
    past_cols = [_column(cols, c) for c in schema.past_real]
    off = dataset.offsets
    starts, origins, eps = [], [], []
    for i in range(len(off) - 1):
        o = _origins(int(off[i + 1] - off[i]), k, h, part)
        starts.append(np.full(len(o), off[i], np.int64))
        origins.append(o)
        eps.append(np.full(len(o), int(cols["episode"][off[i]]), np.int64))
    start = np.concatenate(starts) if starts else np.zeros(0, np.int64)
    origin = np.concatenate(origins) if origins else np.zeros(0, np.int64)
    episode = np.concatenate(eps) if eps else np.zeros(0, np.int64)
    row = start + origin  # global row of each origin
    past_idx = row[:, None] + np.arange(-k + 1, 1)[None, :]
    fut_idx = row[:, None] + np.arange(1, h + 1)[None, :]
    y = cols[schema.target].astype(np.float32)
    past_real = np.stack([c.astype(np.float32) for c in past_cols], axis=-1)
    static_cat = np.stack([cols[c].astype(np.int64) for c in schema.static_cat], axis=-1)
    static_real = np.stack([cols[c].astype(np.float32) for c in schema.static_real], axis=-1)
    return WindowArrays(
        y_past=y[past_idx],
        past_real=past_real[past_idx],
        static_cat=static_cat[row],
        static_real=static_real[row],
        y_future=y[fut_idx],
        episode=episode,
        origin=origin,
    )


@dataclass(frozen=True)
class Normalizer:
    """z-score statistics fitted on the train part; stored in the artifact.

    ``y_*`` scalars (target units); ``past_*`` shape (P,); ``static_*`` shape (S,).
    """

    y_mean: float
    y_std: float
    past_mean: tuple[float, ...]
    past_std: tuple[float, ...]
    static_mean: tuple[float, ...]
    static_std: tuple[float, ...]

    @classmethod
    def fit(cls, dataset, schema: FeatureSchema) -> Normalizer:
        """Statistics over the rows of every episode's train part (static reals: per episode)."""
        off = dataset.offsets
        mask = np.zeros(len(dataset.columns["episode"]), bool)
        for i in range(len(off) - 1):
            a, _ = split_bounds(int(off[i + 1] - off[i]))
            mask[off[i] : off[i] + a] = True
        cols = dataset.columns

        def stats(values: np.ndarray) -> tuple[float, float]:
            v = values.astype(np.float64)
            std = float(v.std())
            return float(v.mean()), std if std > 1e-6 else 1.0

        ym, ys = stats(cols[schema.target][mask])
        past = [stats(_column(cols, c)[mask]) for c in schema.past_real]
        first = off[:-1]
        static = [stats(cols[c][first]) for c in schema.static_real]
        return cls(
            ym,
            ys,
            tuple(m for m, _ in past),
            tuple(s for _, s in past),
            tuple(m for m, _ in static),
            tuple(s for _, s in static),
        )

    def to_dict(self) -> dict:
        return {f: getattr(self, f) for f in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, d: dict) -> Normalizer:
        return cls(
            float(d["y_mean"]),
            float(d["y_std"]),
            tuple(d["past_mean"]),
            tuple(d["past_std"]),
            tuple(d["static_mean"]),
            tuple(d["static_std"]),
        )


def fingerprint(dataset) -> str:
    """SHA-256 (hex, 16 chars) of the dataset's columns and step: identifies training data."""
    digest = hashlib.sha256()
    digest.update(repr(float(dataset.dt_s)).encode())
    for name in sorted(dataset.columns):
        arr = np.ascontiguousarray(dataset.columns[name])
        digest.update(name.encode())
        digest.update(arr.tobytes())
    return digest.hexdigest()[:16]
