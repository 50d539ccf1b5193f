"""Split-conformal calibration of a forecaster's quantiles, checked and stored in its artifact.

Conformalized quantile regression (Romano, Patterson and Candes, "Conformalized Quantile
Regression", NeurIPS 2019), one-sided per quantile level and horizon step: for level q and
step j the conformity score of calibration window i is ``s_ij = y_ij - qhat_ij`` (the realised
metric minus the forecast q-quantile), and the calibrated quantile is ``qhat + c_qj`` with
``c_qj`` the ``ceil((n + 1) q)``-th smallest of the n scores. If calibration and test windows
are exchangeable, ``P(y <= qhat + c) >= q`` (and ``<= q + 1/(n + 1)`` without ties): coverage
of every level is then q up to sampling error, whatever the model learnt. The split must be
data training never saw (not even for early stopping): another dataset seed. Windows of one
episode overlap, so exchangeability holds between episodes, not windows; with thousands of
windows the finite-sample term is far below the one point the goal allows.

After the shift the levels are re-sorted (``maximum.accumulate`` along Q) so quantiles never
cross; that only raises a level that fell below a lower one, so no coverage is lost.

    cal = fit(forecaster, dataset, Part.TEST, data_info={"path": ...})
    fc = CalibratedForecaster(forecaster, cal)        # what models.artifact.load returns when
    save(forecaster, path, extra=cal.to_meta_entry())  # the artifact's meta has "calibration"

Units: offsets in target units (m or deg), shape (h, Q), ordered as ``spec.quantiles``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models.api import Forecaster, ForecastSpec, Window, WindowBatch
from models.errors import ModelError
from models.windowing import Part, fingerprint, make_windows

METHOD = "split-conformal-cqr"
META_KEY = "calibration"
PREDICT_BATCH = 4096  # windows per predict_batch call while fitting (bounded memory)


@dataclass(frozen=True)
class Calibration:
    """Additive per-(step, level) offsets and where they came from.

    ``offsets`` shape (h, Q), target units; ``levels`` the model's quantiles; ``data`` a
    JSON-able description of the calibration split (path, seed, part, episodes, windows,
    fingerprint); ``coverage_before`` / ``coverage_after``: on the calibration split itself.
    """

    levels: tuple[float, ...]
    offsets: np.ndarray
    data: dict
    n_windows: int
    coverage_before: dict[float, float]
    coverage_after: dict[float, float]
    method: str = METHOD

    def apply(self, q: np.ndarray) -> np.ndarray:
        """Calibrated quantiles of raw ``q`` (..., h, Q), same shape, non-decreasing along Q."""
        return np.maximum.accumulate(np.asarray(q) + self.offsets, axis=-1)

    def to_meta(self) -> dict:
        """The artifact metadata entry (plain JSON types)."""
        return {
            "method": self.method,
            "levels": list(self.levels),
            "offsets": np.asarray(self.offsets, np.float64).round(6).tolist(),
            "n_windows": self.n_windows,
            "data": self.data,
            "coverage_before": {repr(q): round(v, 6) for q, v in self.coverage_before.items()},
            "coverage_after": {repr(q): round(v, 6) for q, v in self.coverage_after.items()},
        }

    def to_meta_entry(self) -> dict:
        """``{"calibration": ...}``, for ``models.artifact.save(..., extra=)``."""
        return {META_KEY: self.to_meta()}

    @classmethod
    def from_meta(cls, d: dict, spec: ForecastSpec) -> Calibration:
        """Read back :meth:`to_meta`; ModelError when it does not fit ``spec``."""
        try:
            offsets = np.asarray(d["offsets"], dtype=np.float64)
            levels = tuple(float(q) for q in d["levels"])
            cal = cls(
                levels,
                offsets,
                dict(d["data"]),
                int(d["n_windows"]),
                {float(k): float(v) for k, v in d.get("coverage_before", {}).items()},
                {float(k): float(v) for k, v in d.get("coverage_after", {}).items()},
                str(d["method"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"calibration metadata invalid ({exc!r})") from None
        want = (spec.horizon, len(spec.quantiles))
        if offsets.shape != want or levels != tuple(spec.quantiles):
            raise ModelError(
                f"calibration metadata: offsets {offsets.shape} for levels {list(levels)}, "
                f"expected {want} for the model's levels {list(spec.quantiles)}"
            )
        if not np.isfinite(offsets).all():
            raise ModelError("calibration metadata: offsets not finite")
        return cal


class CalibratedForecaster:
    """A forecaster whose quantiles are shifted by a :class:`Calibration` (the Forecaster
    protocol: ``spec``, ``predict`` (h, Q), ``predict_batch`` (B, h, Q)). ``base`` is the raw
    forecaster; other attributes (``meta``, ``module``, ``engine``, ...) are the base's."""

    def __init__(self, base: Forecaster, calibration: Calibration) -> None:
        if isinstance(base, CalibratedForecaster):
            base = base.base
        self.base = base
        self.calibration = calibration
        self.spec = base.spec
        self._offsets = np.asarray(calibration.offsets, np.float64)

    def predict(self, window: Window) -> np.ndarray:
        q = self.base.predict(window) + self._offsets
        return np.maximum.accumulate(q, axis=-1)

    def predict_batch(self, batch: WindowBatch) -> np.ndarray:
        return self.calibration.apply(self.base.predict_batch(batch))

    def __getattr__(self, name: str):
        return getattr(self.base, name)


def raw(forecaster: Forecaster) -> Forecaster:
    """The uncalibrated forecaster behind ``forecaster`` (itself when not calibrated)."""
    return forecaster.base if isinstance(forecaster, CalibratedForecaster) else forecaster


def coverage(y: np.ndarray, q: np.ndarray, levels) -> dict[float, float]:
    """Empirical coverage per level: the share of (window, step) with ``y <= q``.
    ``y`` (N, h), ``q`` (N, h, Q)."""
    y = np.asarray(y, np.float64)[..., None]
    hit = (y <= np.asarray(q, np.float64)).reshape(-1, len(levels))
    return {float(lv): float(v) for lv, v in zip(levels, hit.mean(0), strict=True)}


def coverage_ci95(
    y: np.ndarray, q: np.ndarray, levels, episode: np.ndarray, n_boot: int = 1000, seed: int = 0
) -> dict[float, tuple[float, float]]:
    """95 % interval of each level's coverage (:func:`coverage`) by resampling whole episodes
    (percentile bootstrap): windows of one episode overlap and share its conditions, so the
    episode, not the window, is the unit that is drawn independently (module docstring). How
    closely a held-out set can check "coverage within 1 point of q" is this interval's width.
    ``episode`` (N,) the windows' episode ids."""
    y = np.asarray(y, np.float64)[..., None]
    hit = (y <= np.asarray(q, np.float64)).sum(1).astype(np.float64)  # (N, Q) over the steps
    _, inv = np.unique(np.asarray(episode), return_inverse=True)
    n_ep = int(inv.max()) + 1 if inv.size else 0
    if n_ep == 0:
        return {float(lv): (math.nan, math.nan) for lv in levels}
    hits = np.stack([np.bincount(inv, hit[:, j], n_ep) for j in range(hit.shape[1])], 1)
    cells = np.bincount(inv, minlength=n_ep).astype(np.float64) * y.shape[1]
    rng = np.random.default_rng(seed)
    w = rng.multinomial(n_ep, np.full(n_ep, 1.0 / n_ep), size=n_boot).astype(np.float64)
    boot = (w @ hits) / (w @ cells)[:, None]  # (n_boot, Q)
    lo, hi = np.percentile(boot, [2.5, 97.5], axis=0)
    return {float(lv): (float(a), float(b)) for lv, a, b in zip(levels, lo, hi, strict=True)}


def conformal_offsets(scores: np.ndarray, levels) -> np.ndarray:
    """Per (step, level) the ``ceil((n + 1) q)``-th smallest score; ``scores`` (n, h, Q) =
    y - qhat. Shape (h, Q). Needs n >= 1 / (1 - max(levels)) - 1 windows for the top level."""
    n = scores.shape[0]
    s = np.sort(scores, axis=0)
    out = np.empty(scores.shape[1:])
    for i, q in enumerate(levels):
        rank = math.ceil((n + 1) * q)  # 1-based
        if rank > n:
            raise ModelError(
                f"calibration: {n} windows are too few for level {q} "
                f"(need at least {math.ceil(q / (1 - q))})"
            )
        out[:, i] = s[max(rank, 1) - 1, :, i]
    return out


def predict_all(forecaster: Forecaster, windows) -> np.ndarray:
    """(N, h, Q) forecasts of all ``windows`` (models.windowing.WindowArrays), in batches."""
    parts = [
        np.asarray(forecaster.predict_batch(windows.batch(slice(i, i + PREDICT_BATCH))))
        for i in range(0, len(windows), PREDICT_BATCH)
    ]
    spec = forecaster.spec
    return (
        np.concatenate(parts)
        if parts
        else np.zeros((0, spec.horizon, len(spec.quantiles)), np.float64)
    )


def fit(
    forecaster: Forecaster,
    dataset,
    part: Part | None = Part.TEST,
    data_info: dict | None = None,
    training_fingerprint: str | None = None,
) -> Calibration:
    """Calibrate ``forecaster`` (its raw quantiles) on the windows of ``part`` of ``dataset``
    (None: every stride-1 window of every episode). ``training_fingerprint``: the artifact's
    training-data fingerprint; calibrating on that same dataset is refused (ModelError)."""
    base = raw(forecaster)
    spec = base.spec
    fp = fingerprint(dataset)
    if training_fingerprint is not None and fp == training_fingerprint:
        raise ModelError(
            "calibration data is the model's training data (same fingerprint "
            f"{fp}): calibrate on a split training never saw (another dataset seed)"
        )
    k, h = spec.context_length, spec.horizon
    parts = (Part.TRAIN, Part.VAL, Part.TEST) if part is None else (part,)
    preds, ys, n_ep = [], [], set()
    for p in parts:
        w = make_windows(dataset, spec.schema, k, h, p)
        preds.append(predict_all(base, w))
        ys.append(w.y_future.astype(np.float64))
        n_ep.update(np.unique(w.episode).tolist())
    pred, y = np.concatenate(preds), np.concatenate(ys)
    if len(y) == 0:
        raise ModelError("calibration: the calibration split has no windows")
    levels = tuple(spec.quantiles)
    offsets = conformal_offsets(y[..., None] - pred, levels)
    cal_pred = np.maximum.accumulate(pred + offsets, axis=-1)
    data = {
        "seed": dataset.seed,
        "part": "all" if part is None else part.value,
        "n_episodes": len(n_ep),
        "n_windows": int(len(y)),
        "fingerprint": fp,
        **(data_info or {}),
    }
    return Calibration(
        levels,
        offsets,
        data,
        int(len(y)),
        coverage(y, pred, levels),
        coverage(y, cal_pred, levels),
    )
